# WholeBodyVLA's published MuJoCo protocol (their Table 3, anchors.md section 3): 0.3 m/s forward, 0.3 m/s lateral,
# 0.3 rad/s turn for 5 s, then 10 s at zero command; error = final pose against the integrated command.
# Thresholds are the published LMO errors (position m / yaw rad): to pass is to match or beat them.
# CoM sway: arm motion replayed at 2x speed and 1.5x amplitude while pushed (up to 150 N, yaw torque up to 30 N m).
name: wbvla_table3
scenarios:
  - name: forward
    segments:
      - {u: [1, 0, 0, stand], duration_s: 5}
      - {primitive: stabilize, duration_s: 10}
    pass: {position_error_m: 0.21, heading_error_rad: 0.05}

  - name: lateral
    segments:
      - {u: [0, 1, 0, stand], duration_s: 5}
      - {primitive: stabilize, duration_s: 10}
    pass: {position_error_m: 0.55, heading_error_rad: 0.06}

  - name: turn
    segments:
      - {u: [0, 0, 1, stand], duration_s: 5}
      - {primitive: stabilize, duration_s: 10}
    pass: {position_error_m: 0.05, heading_error_rad: 0.19}

  - name: sway_stand
    upper_body: {clips: [reach, lift_and_hold, push], speed: 2.0, amplitude: 1.5}
    pushes: {force_n: 150, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments:
      - {primitive: stabilize, duration_s: 10}
    pass: {com_sway_rms_m: 0.03}

  - name: sway_squat
    upper_body: {clips: [reach, lift_and_hold, push], speed: 2.0, amplitude: 1.5}
    pushes: {force_n: 150, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments:
      - {primitive: squat_place, height: 0.66, duration_s: 10}
    pass: {com_sway_rms_m: 0.03}
