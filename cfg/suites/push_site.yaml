# Where the protocol's push topples a policy: the same 150 N force (U(0.5, 1) x force_n, random horizontal direction,
# 0.1 s, every 3 s) on the torso, where wbvla_table3 and sway_diagnostic put it, and on the pelvis, with the arms
# still and the robot told to stand. The same momentum on either body; the torso's is above the CoM, on the waist.
#   python -m twist_lmo.eval <expid> --suite cfg/suites/push_site.yaml --seeds 20
# In-process only: sim2sim's protocol carries a torso wrench.
name: push_site
scenarios:
  - name: force_on_torso
    pushes: {force_n: 150, torque_nm: 0, interval_s: 3.0, duration_s: 0.1}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}

  - name: force_on_pelvis
    pushes: {force_n: 150, torque_nm: 0, interval_s: 3.0, duration_s: 0.1, body: pelvis}
    segments: [{primitive: stabilize, duration_s: 10}]
    pass: {com_sway_rms_m: 0.03}
