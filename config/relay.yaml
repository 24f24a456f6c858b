# rcm_relay node: a transport fault between two processes (fault campaign). Units in brackets.
# A JSON mapping of fault settings on <control_topic> (std_msgs/String) starts a fault, an empty
# string clears it; outside a fault the relay forwards every message unchanged.
rcm_relay:
  ros__parameters:
    topic_in: /PSM1/measured_js_raw          # subscribed
    topic_out: /PSM1/measured_js             # published
    message_type: sensor_msgs/msg/JointState # <package>/msg/<Type>
    qos_depth: 10                            # [messages] both sides
    best_effort: false                       # reliable (false) or best-effort QoS, both sides
    control_topic: /rcm_relay/control        # std_msgs/String: JSON settings = fault on, "" = off
    active_at_start: false                   # fault active before any message on active_topic
    release_resolution_s: 0.0005             # [s] shortest wait of the timer that sends what is due
    # the fault's default settings (rcm_control/relay.py RelayConfig); control messages override them
    mode: disturb                            # disturb | stop | freeze
    delay_s: 0.0                             # [s] added latency
    delay_jitter_s: 0.0                      # [s] uniform extra latency in [0, jitter)
    drop_fraction: 0.0                       # [-] share dropped
    duplicate_fraction: 0.0                  # [-] share sent twice
    reorder_fraction: 0.0                    # [-] share held back behind the next message
    stamp_offset_s: 0.0                      # [s] added to header stamps (clock ahead > 0)
    corrupt: none                            # none | black | saturated | blur (Image) |
                                             #   nan | jump | wrong_names | short (JointState)
    corrupt_index: 0                         # [-] the joint a joint corruption hits
    corrupt_size: 0.0                        # [rad or m] jump of that joint, or [px] blur kernel
    seed: 1                                  # [-]
