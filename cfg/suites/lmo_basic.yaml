# The LMO task suite (docs/suites.md). Targets from issue 3: no fall; stop position error <= 0.15 m;
# turn heading error <= 10 deg (0.1745 rad); heading drift <= 0.1 rad elsewhere; <= 2 extra touchdowns after a
# stop; height error <= 0.03 m once settled after a squat.
name: lmo_basic
scenarios:
  - name: stand
    segments:
      - {primitive: stabilize, duration_s: 10}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1, extra_touchdowns: 2}

  - name: forward_2m
    segments:
      - {primitive: stabilize, duration_s: 1}
      - {primitive: approach, until: {distance_m: 2.0}, timeout_s: 15}
      - {primitive: stabilize, duration_s: 4}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1, extra_touchdowns: 2}

  - name: lateral_1m
    segments:
      - {primitive: stabilize, duration_s: 1}
      - {primitive: sidestep_align, sign: 1, until: {distance_m: 1.0}, timeout_s: 12}
      - {primitive: stabilize, duration_s: 4}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1, extra_touchdowns: 2}

  - name: turn_90
    segments:
      - {primitive: stabilize, duration_s: 1}
      - {primitive: turn_to_target, sign: 1, until: {heading_deg: 90}, timeout_s: 12}
      - {primitive: stabilize, duration_s: 4}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1745, extra_touchdowns: 2}

  - name: squat
    segments:
      - {primitive: stabilize, duration_s: 1}
      - {primitive: squat_place, height: 0.62, duration_s: 5}
      - {primitive: stabilize, duration_s: 5}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1, height_error_m: 0.03, extra_touchdowns: 2}

  - name: carry_walk
    upper_body: {pose: carry}
    payload: {left_hand_kg: 1.0, right_hand_kg: 1.0}
    segments:
      - {primitive: stabilize, duration_s: 2}
      - {primitive: approach, until: {distance_m: 1.0}, timeout_s: 10}
      - {primitive: stabilize, duration_s: 4}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1, extra_touchdowns: 2}

  - name: place
    segments:
      - {primitive: stabilize, duration_s: 1}
      - {primitive: sidestep_align, sign: -1, until: {distance_m: 0.2}, timeout_s: 6}
      - {primitive: turn_to_target, sign: 1, until: {heading_deg: 20}, timeout_s: 6}
      - {primitive: squat_place, height: 0.66, duration_s: 4}
      - {primitive: stabilize, duration_s: 3}
    pass: {position_error_m: 0.15, heading_error_rad: 0.1745, height_error_m: 0.03, extra_touchdowns: 2}
