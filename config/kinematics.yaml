# Which arm and tool files make the robot, and where the chain is split.
arm: psm_classic          # config/arm/<arm>.yaml
tool: lnd_400006          # config/tool/<tool>.yaml
n_out_of_view: 4          # n_b: joints 1..n_b (yaw, pitch, insertion, roll) are out of the camera view
