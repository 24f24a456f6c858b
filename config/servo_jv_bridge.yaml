# servo_jv -> servo_jp bridge for a real dVRK (which has no servo_jv). Units in brackets.
servo_jv_bridge:
  ros__parameters:
    arm: psm_classic                 # config/arm/<arm>.yaml
    tool: lnd_400006                 # config/tool/<tool>.yaml
    rate_hz: 200.0                   # [Hz] servo_jp publishing rate (dVRK examples: 100-200 Hz)
    servo_jv_topic: /PSM1/servo_jv   # in: sensor_msgs/JointState velocity
    setpoint_js_topic: /PSM1/setpoint_js   # in: the arm's PID setpoint
    servo_jp_topic: /PSM1/servo_jp   # out: position + velocity feed-forward
    command_timeout_s: 0.05          # [s] older servo_jv holds position
    setpoint_timeout_s: 0.2          # [s] older setpoint_js stops publishing
    resync_revolute_rad: 0.02        # [rad] restart from setpoint_js beyond this gap
    resync_prismatic_m: 0.002        # [m] same for the insertion joint
    max_step_s: 0.02                 # [s] a late tick integrates the time since the last one, at most this
    setpoint_lag_s: 0.01             # [s] setpoint_js lags the command by up to one 100 Hz console period
    resync_speed_margin: 1.5         # [-] allowed extra gap: margin x (lag + tick + setpoint age) x speed
                                     #   (8 rad/s: 0.02 + 1.5 x 0.025 x 8 = 0.32 rad at a 10 ms old setpoint)
