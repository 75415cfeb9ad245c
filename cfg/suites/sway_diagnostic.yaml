# Which part of wbvla_table3's sway protocol a policy falls to: the quiet stance (the floor), its arm motion (1x, and
# the protocol's 1.5x amplitude at 2x speed) with no pushes, its pushes (150 N torso force and/or 30 N m yaw torque,
# every 3 s for 0.1 s) with the arms still, both at 1x arms, and the squat's arms and pushes apart.
#   python -m twist_lmo.eval <expid> --suite cfg/suites/sway_diagnostic.yaml --seeds 10
name: sway_diagnostic
scenarios:
  - name: quiet
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: arms_1x
    upper_body: {clips: [reach, lift_and_hold, push], speed: 1.0, amplitude: 1.0}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: arms_protocol
    upper_body: {clips: [reach, lift_and_hold, push], speed: 2.0, amplitude: 1.5}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: push_force
    pushes: {force_n: 150, torque_nm: 0, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: push_torque
    pushes: {force_n: 0, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: push_both
    pushes: {force_n: 150, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: arms_1x_pushed
    upper_body: {clips: [reach, lift_and_hold, push], speed: 1.0, amplitude: 1.0}
    pushes: {force_n: 150, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: squat_arms_protocol
    upper_body: {clips: [reach, lift_and_hold, push], speed: 2.0, amplitude: 1.5}
    segments: [{primitive: squat_place, height: 0.66, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: squat_push_both
    pushes: {force_n: 150, torque_nm: 30, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: squat_place, height: 0.66, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}
