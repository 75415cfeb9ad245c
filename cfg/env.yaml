# The LMO environment: every key here may be overridden on the command line as env.<key>=<value>.
env:
  mjcf: assets/scene_flat.xml       # physics (dt 0.005, solver) and PD gains are stated in the model
  num_envs: 512                     # 1024 until session 10: on a 2-core AVX2 host 512 runs twice the iterations per
                                    #   minute; in 60 min as many lmo_basic passes, better wbvla forward/lateral (t19, docs/teacher.md)
  threads: 0                        # mujoco.batch threads, 0 = all cores
  seed: 0
  decimation: 4                     # physics substeps per control step: 0.005 s x 4 = 50 Hz
  episode_length_s: 20.0
  action_scale: 0.25                # leg target = default pose + action_scale * action (rad)
  action_clip: 10.0
  gait_period_s: 0.8                # gait clock period (left swings in the first half)
  gait_prior:                       # clock-driven swing added to the leg targets while moving (twist_lmo/gait.py)
    amplitude: 0.35                 # rad of hip pitch at mid-swing (knee 2x, ankle -1x): about 7 cm of foot lift
    ramp_s: 0.2                     # the swing fades in and out over this when moving starts or stops
    fade: braking                   # after a stop the swing fades out over the reference's last ramp_s of braking, so it
                                    #   has ended when the reference comes to rest (braking), or after that (at_rest, until
                                    #   session 22: t37 made 81 of its 104 touchdowns at rest within 0.4 s of it). t38 with
                                    #   braking: 5 of 70 lmo_basic runs with 3+ extra touchdowns, t37 10 (docs/teacher.md)
    step_request: false             # one more action, with which the policy may call for the swing while told to stand
                                    #   (twist_lmo/gait.py). Off: on the default's push schedule, with the CoM terms and
                                    #   push_recovery_s 1, t73 fell in 4 of 10 push_force runs and its replicate t74 in 7
                                    #   (t66 6); neither asks in more than 5 of 16 pushes (sessions 42-43, docs/teacher.md)
    committed_step: false           # with step_request: a request that starts the swing holds it for the named leg's
                                    #   whole step, and the swing ends there (twist_lmo/gait.py; session 43)
    squat:                          # squat posture from the reference height: hip-over-ankle = L cos(a0 + a),
      leg_length: 0.632             #   L, m   (fitted to assets/g1_23dof.xml's kinematics, tests/test_gait.py)
      base_flexion: 0.15            #   a0, rad
  short_history_length: 0           # past policy frames kept by the env (0 = current frame only)
  soft_joint_limit: 0.95            # fraction of the joint range beyond which joint_pos_limits penalises
  init_joint_noise: 0.05            # rad, uniform, legs only
  observation_noise: true
  curriculum:                       # level in [0, 2], moved each iteration on the realised share of the commanded
    start: 0.0                      #   speed and yaw rate (twist_lmo/curriculum.py): assist = 1 - level,
    promote: 0.5                    #   disturbance (pushes, arm motion, payloads) = level - 1
    demote: 0.3                     # tracking score >= promote and falls <= max_falls: level + step
    max_falls: 0.2                  # score < demote or more falls than this per robot per episode: level - step
    step: 0.02
    assist_until: 0.4               # share of the training budget by which the assist is gone regardless (level >= 1)
    disturb_until: 0.85             # ... and by which the disturbance is full regardless (level 2), rising from 1 at assist_until
    calm_share: 0.25                # share of the envs the disturbance never reaches (no pushes, arm motion, payloads):
                                    #   all three of its runs (t52, t53, t55) beat wbvla's published stops, one of the
                                    #   three runs without it (t47) did; lmo_basic alike (docs/teacher.md, sessions 31-32)
  assist:                           # upright assist at assist 1: roll/pitch spring-damper torque on the torso, from the
    stiffness: 300.0                #   pelvis orientation (N m/rad; the toppling stiffness m g h = 33 x 9.81 x 0.7 = 227)
    damping: 30.0                   # N m s/rad. Measured: with it, the gait prior alone steps for 5 s without a fall

  commands:
    cruise_speed: [0.3, 0.3, 0.3]   # |target| per set flag: x m/s, y m/s, yaw rad/s
    max_accel: [0.6, 0.6, 0.8]      # reference rate limits: m/s^2, m/s^2, rad/s^2
    height_range: [0.62, 0.78]      # squat .. stand pelvis height, m
    height_rate: 0.15               # m/s
    goal_leash: {position: 0.5, heading: 0.5}   # m, rad: the most the integrated goals lead the robot
    stop_goal: braking              # on a stop the position goal leads by at most the distance the reference has left to
                                    #   brake (braking; twist_lmo/commands.py) or keeps its lead (lead, until session 21):
                                    #   t37 with it and the true CoM 60 of 70 lmo_basic runs in 60 min, t31 (lead) 56;
                                    #   students: s30 58, s29 (lead) 49 (docs/teacher.md, docs/student.md)
    sampler:
      segment_s: [1.5, 5.0]
      stand_p: 0.15
      squat_p: 0.15
      squat_bottom_p: 0.5           # share of squat segments at the bottom height: t27 with it passed 33 of 40 squats
                                    #   at four checkpoints, t26 (uniform heights) 0 of 40 (docs/teacher.md, session 16)
      squat_boost: null             # or {tolerance: m, max_factor}: the squat's weight x clip(error / tolerance, 1,
                                    #   max_factor), from the mean height error at the squat's bottom on the last
                                    #   iteration's rollouts (progress.csv: squat_height_error, squat_boost). Off: t79
                                    #   with {0.015, 3} held its squats 0.029 m high (median, 20 seeds; 35 of 40 squat
                                    #   and place runs), no tighter than the runs before it (session 46, docs/teacher.md)
      move_p: 0.7
      single_axis_p: 0.7
      move_squat_p: 0.25
      speed_scale: [0.5, 2.0]       # goal speed = cruise x U(range) per axis and segment (evaluation: cruise)
      final_speed_scale: null       # the range at full disturbance, reached linearly from speed_scale as the
                                    #   disturbance rises (WholeBodyVLA's stage II: cruise speeds); null: speed_scale throughout.
                                    #   t39 with [1.0, 1.0]: lmo_basic 28 of 70 in 60 min, forward 0.057 m/s for 0.3 (t38: 58,
                                    #   0.277; docs/teacher.md)

  observations:
    policy:                         # deployable: what the robot itself measures and is told
      command: {}
      reference: {}
      heading_error: {noise: 0.02}
      gait_clock: {}
      base_ang_vel: {scale: 0.25, noise: 0.2}
      projected_gravity: {noise: 0.05}
      joint_pos_rel: {noise: 0.01}
      joint_vel: {scale: 0.05, noise: 1.5}
      last_action: {}
    privileged:                     # teacher and critic only
      base_lin_vel: {scale: 2.0}
      position_error: {scale: 2.0}
      base_height: {}
      foot_contact_forces: {scale: 0.005}
      foot_heights: {scale: 10.0}
      friction: {}
      mass_and_com: {}
      gain_scales: {}
      payloads: {}
      action_delay: {}
      # lin_vel_error_mean: {scale: 2.0}  # what track_lin_vel_xy_mean_exp pays on (session 49; off with it)
      # com_offset: {scale: 10.0}     # the whole-body CoM over the feet and its velocity, heading frame. Off: t71 with
      # com_lin_vel: {scale: 2.0}     #   them fell in 7 of 10 push_force runs (t69 10) and 14 of 140 lmo_basic runs
      #                               #   (t69 3; session 42, docs/teacher.md)

  rewards:                          # weight x term x dt, summed; one line per term
    track_lin_vel_xy_exp: {weight: 2.0, sigma: 0.5}
    track_ang_vel_z_exp: {weight: 1.5, sigma: 0.5}
    # a fine velocity kernel (session 17, t28): σ 0.5 barely sees t27's 0.08 m/s forward lag or its 0.04 m/s drift
    #   while sidestepping; with it lmo_basic 113 of 210 runs at 500/600/725 iterations against t27's 80 at
    #   500/600/700 (docs/teacher.md). Weight 2 since session 28 (t47): at weight 1 the teachers walked 1-20 % slow
    #   (t45 0.275 m/s for 0.3, t46 0.241), t47 walks at 0.298 and stops the timed wbvla forward walk 0.038 m off
    #   at the median (t45 0.250), lmo_basic 131 of 140 runs with 20 seeds (t45 132); its replicates t48 and t50 walk
    #   at 0.272 and 0.233 and stop 0.147 and 0.387 m off (session 29): not shown better than weight 1, nor worse
    track_lin_vel_xy_fine: {term: track_lin_vel_xy_exp, weight: 2.0, sigma: 0.15}
    # track_lin_vel_xy_mean_exp: {weight: 2.0, sigma: 0.1}   # the velocity error over the last gait period, with the
    #   privileged lin_vel_error_mean. Off: t85 + t86 passed 43 of wbvla's 60 timed stops (t83 + t84 26; t85's turn
    #   0.017 m) but fell 11 times in 280 lmo_basic runs (7) and lost 7 of 80 squats and places (0; session 49)
    track_height_exp: {weight: 1.5, sigma: 0.06}
    track_heading_exp: {weight: 1.0, sigma: 0.3}
    track_position_exp: {weight: 1.0, sigma: 0.3}
    # fine kernels beside the coarse ones (session 7, t16): stop errors 0.045-0.055 m where t12 stopped 0.065-0.10 off
    track_heading_fine: {term: track_heading_exp, weight: 1.0, sigma: 0.1}
    track_position_fine: {term: track_position_exp, weight: 1.0, sigma: 0.1}
    # the position error across the reference velocity (session 18, t31): holding the line is paid without paying
    #   for the lag along it (t29's weight 2.5 on the full kernel held turns and places but fell on every forward
    #   walk); lmo_basic 56 of 70 runs at 60 min, t28 33 (docs/teacher.md)
    track_position_cross: {term: track_position_cross_exp, weight: 1.5, sigma: 0.3}
    # session 8, t18: lmo_basic 21/21 (t16 17/21): the CoM over the feet while standing, and a fine height kernel
    track_height_fine: {term: track_height_exp, weight: 1.0, sigma: 0.03}
    # session 47, t81: the fine kernel again while told to hold a squat, so the squat gets t80's weight 2 and the walk
    #   keeps 1: 40 of 40 squats and places with 20 seeds (median height error 0.014 m), 135/140 (docs/teacher.md)
    track_height_squat: {term: track_height_squat_exp, weight: 1.0, sigma: 0.03}
    lin_vel_z_l2: {weight: -1.0}
    ang_vel_xy_l2: {weight: -0.05}
    flat_orientation_l2: {weight: -5.0}
    # The walk rocked the pelvis 23-31 deg peak to peak (the probe's roll range; t57). Taxing tilt and rate on both axes
    #   flattened it but slowed the forward walk (t62, session 36: 16 deg, 0.227 m/s for 0.3); the roll alone, since
    #   session 37 (t63): 13.5 deg at 0.292 m/s, lmo_basic 132/140 and 21/21 in seeds 0-2 (docs/teacher.md)
    base_roll_l2: {weight: -20.0}
    roll_rate_l2: {weight: -0.7}
    action_rate_l2: {weight: -0.01}
    action_acc_l2: {weight: -0.005}
    joint_acc_l2: {weight: -2.5e-7}
    joint_torques_l2: {weight: -1.0e-5}
    joint_pos_limits: {weight: -2.0}
    joint_deviation_l1:
      weight: -0.2
      joints: [left_hip_roll_joint, left_hip_yaw_joint, right_hip_roll_joint, right_hip_yaw_joint]
    feet_air_time: {weight: 1.0, threshold: 0.3}
    feet_phase: {weight: 1.0, swing_height: 0.07, sigma: 0.05}
    feet_slip: {weight: -0.25}
    feet_flat_l2: {weight: -10.0}   # stance soles parallel to the ground (t15 squatted on one foot's toes)
    com_over_feet_l2: {weight: -20.0}   # CoM over the feet while standing (t16 tipped backward rising from a squat)
    stand_still: {weight: -2.0}
    # each step taken at rest (session 33): t55's lmo_basic misses were mostly a third touchdown after a stop; with it
    #   t56 127 and t57 136 of 140 runs (20 seeds), 2 and 1 failing on touchdowns alone; both fall more under the
    #   sway protocol's push and arms (7-10 of 10 runs, the runs before 0-6; docs/teacher.md). Its gates, steps left
    #   free after a push (push_recovery_s) or under moving arms (max_arm_speed), are off: with both, t58 fell in none
    #   of 10 protocol-arms runs and t60 in 8; t59 with the arm gate alone in all 10 (sessions 34-35)
    touchdowns_at_rest: {weight: -25.0}
    feet_lateral_distance: {weight: -10.0, min_distance: 0.16}
    termination: {weight: -100.0}

  terminations:
    base_too_low: {min_height: 0.45}
    base_tilted: {max_tilt: 0.8}

  upper_body:
    enabled: true
    clip_p: 0.4                     # share of envs replaying manipulation clips (others: random poses)
    cadence_s: [1.0, 3.0]
    clip_speed: [0.7, 2.0]          # time warp; 2.0 and the amplitude's 1.5 are wbvla's sway protocol, since session 39:
                                    #   t65 and t66 fall in 1 and 0 of 10 sway_diagnostic arms_protocol runs, t64 with
                                    #   [0.7, 1.5] and [0, 1.0] in 10 (docs/teacher.md)
    clip_noise: 0.05                # rad
    amplitude: [0.0, 1.5]           # pose and clip amplitude at disturbance level 0 .. 1 (curriculum)
    max_deviation:                  # rad, at amplitude 1
      waist_yaw_joint: 0.3
      waist_roll_joint: 0.15
      waist_pitch_joint: 0.2
      left_shoulder_pitch_joint: 1.0
      left_shoulder_roll_joint: 0.5
      left_shoulder_yaw_joint: 0.5
      left_elbow_joint: 0.6
      right_shoulder_pitch_joint: 1.0
      right_shoulder_roll_joint: 0.5
      right_shoulder_yaw_joint: 0.5
      right_elbow_joint: 0.6

  push:
    enabled: true
    interval_s: [4.0, 8.0]
    max_velocity: 0.5               # m/s added to the base, uniform per axis (at disturbance level 1)
    max_angular_velocity: 0.0       # rad/s added to the kick's pelvis roll and pitch rates, uniform per axis (level 1).
                                    #   Off: t77 at 0.8 fell in 9 of 10 push_force runs (t66 6) and sidestepped 34-39 %
                                    #   slow (docs/teacher.md, session 44)
    force_n: 0.0                    # and/or a torso force |F| = U(0.5, 1) x force_n, random horizontal direction,
    torque_nm: 0.0                  #   with a yaw torque U(-1, 1) x torque_nm, held duration_s (the shape of
    duration_s: 0.1                 #   wbvla_table3's pushes: 150 N, 30 N m, 0.1 s)
    wrench_at_rest_only: false      # the torso wrench only for robots told to stand (the velocity kick for all). Off:
                                    #   with 150 N / 30 N m, t67 fell in 10 of 10 sway_diagnostic push_force runs, t68
                                    #   (recovery steps free) in 8, the default t66 in 6 (docs/teacher.md, session 40)
    wrench_full_at: 1.0             # disturbance level at which the torso wrench is at full strength, rising in proportion
                                    #   before (1: with the arms and payloads). t69 at 0.3 (the full 150 N from minute
                                    #   ~31, not ~49) fell in 10 of 10 push_force runs (docs/teacher.md, session 41)
    wrench_moving_share: 1.0        # share of the wrench for robots told to move (wrench_at_rest_only: 0). t70 at 0.5
                                    #   fell in 9 of 10 push_force runs and walked forward 17 % slow (session 41)
    wrench_replaces_kick: false     # a robot the torso wrench reaches gets no velocity kick on that push (with
                                    #   wrench_at_rest_only: the wrench at rest, the kick while moving). Off: t76 with it
                                    #   fell in 9 of 10 push_force runs, 5 of 10 under the protocol's arms (session 44)

  randomization:                    # applied per env at reset; each switchable
    friction: {enabled: true, range: [0.4, 1.25]}
    link_masses: {enabled: true, scale: [0.9, 1.1]}
    torso_com: {enabled: true, offset: [-0.03, 0.03]}
    payloads: {enabled: true, hand_kg: [0.0, 1.5], torso_kg: [-1.0, 3.0], probability: 0.5}
                                    # hands to 1.5 kg since session 48, so the suite's 1 kg carry is inside the range:
                                    #   t83 and t84 carried 38 of 40 with 20 seeds and passed 270 of 280 lmo_basic runs,
                                    #   t81 and t82 with [0, 1] 32 and 260 (same seeds; docs/teacher.md)
    pd_gains: {enabled: true, kp_scale: [0.9, 1.1], kd_scale: [0.9, 1.1]}
    action_delay: {enabled: true, steps: [0, 1]}
    sensor_lag: {enabled: true, steps: [0, 1]}
