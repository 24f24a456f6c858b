# Console tool names (the arm's tool_type topic, "<NAME>:<model>", sometimes followed by a "[..]"
# revision suffix) -> the tool file in config/tool/ that models it (rcm_control/tool_type.py).
# Names as in jhu-dvrk/sawIntuitiveResearchKit share/tool/*.json.
tool_types:
  LARGE_NEEDLE_DRIVER:400006: lnd_400006
  LARGE_NEEDLE_DRIVER:420006: lnd_420006
