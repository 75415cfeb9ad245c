# LMO student: distils a teacher run into the deployable policy (python -m twist_lmo.student, train_student.sh).
# Extends teacher.yaml. With student.env_from_teacher (default) the env section is the TEACHER RUN's saved env config,
# then the env keys below, then command-line overrides; a setup the teacher cannot serve (robot/MJCF, joint order,
# action set, control rate, policy or privileged terms) is refused with the list of differences.
base: teacher

env:
  short_history_length: 5           # past policy frames the student sees (the teacher's own view is rebuilt for it)
  commands:
    stop_goal: braking              # a stop caps the position goal's lead at the braking distance, for the teacher's
                                    #   privileged goal and the student's odometry goal alike (docs/commands.md): s30 from
                                    #   t31 with it 58 of 70 lmo_basic runs, s29 without 49 (docs/student.md, session 20);
                                    #   here because a student's env is its teacher's saved one (a lead teacher's too)
  observations:
    policy:                         # added after the teacher's policy terms; the teacher's view leaves it out
      odometry_position_error: {noise: 0.02}   # the position goal against the leg odometry (docs/commands.md): a
                                    #   deployable stand-in for the teacher's privileged position_error; s19 15/21, s18 without 11/21

teacher:                            # the run being distilled; expid comes from the command line
  expid: null
  checkpoint: null                  # null = the teacher's selected checkpoint (selected.json), else its latest; N = model_N.pt (pinned in teacher.json)

train:
  seed: 2
  max_minutes: 30
  eval_interval: 100
  runner:
    torch_compile_mode: null        # eager: no student has been trained or measured compiled
    obs_groups:
      actor: [policy]               # the deployable group only (enforced; no privileged term reaches the actor)
      critic: [teacher_policy, privileged]  # the critic is not deployed: the teacher's inputs, so it can start from the teacher's critic
    actor:                          # student.policy=gru|lstm turns this into an RNNModel (student.rnn)
      class_name: MLPModel
      hidden_dims: [256, 128, 128]
      activation: elu
      obs_normalization: true
      distribution_cfg: {class_name: GaussianDistribution, init_std: 0.5}
    algorithm:                      # rlbc's PPO (other keys as in teacher.yaml). Fixed rate: with the adaptive
      schedule: fixed               #   schedule the BC term's own policy change drives the KL up and the rate to 1e-5
      learning_rate: 5.0e-4
      symmetry_cfg: null            # the BC term takes PPO's auxiliary-loss slot (student_algos.PPOWithBC)

student:
  algo: dagger                      # dagger (aggregated dataset) | rlbc (PPO + BC, TWIST-style) | distill (rsl-rl Distillation)
  policy: mlp                       # mlp | gru | lstm
  rnn: {rnn_hidden_dim: 128, rnn_num_layers: 1, hidden_dims: [128, 128]}
  env_from_teacher: true
  init_critic_from_teacher: true    # rlbc: when the critic's inputs and model match the teacher's
  estimator:                        # dagger + mlp: the actor regresses these privileged terms from its own inputs and
    enabled: false                  #   sees the estimate (twist_lmo/estimator.py); the MSE enters DAgger's loss
    terms: [base_lin_vel]
    hidden_dims: [128, 64]
    weight: 1.0

  bc:                               # rlbc: weight of MSE(student mean action, teacher action) on the student's states,
    start: 1.0                      #   an explicit function of the iteration (no compounding decay), logged per iteration
    hold_iterations: 100
    decay_iterations: 200
    shape: cosine                   # constant | linear | cosine
    floor: 0.1

  dagger:
    beta:                           # probability that an env executes the teacher's action at a step
      start: 0.8
      hold_iterations: 0
      decay_iterations: 50
      shape: linear
      floor: 0.0
    dataset_size: 200000            # bound of the aggregated dataset, in samples (segments of num_steps_per_env)
    dataset_max_mb: 512             # and in memory (the smaller bound wins; long histories make samples large)
    num_updates: 50                 # gradient steps on the aggregate per iteration
    mini_batch_size: 4096           # samples per step (recurrent: num_steps_per_env-long segments)
    learning_rate: 1.0e-3
    max_grad_norm: 1.0
    save_dataset: true              # dagger_dataset.pt next to the checkpoints, restored on resume
    mirror: true                    # also fit every sample's mirror image (mdp.symmetry): s17 17/21, s15 without 9/21;
                                    #   MLP students without the estimator only (others train without it)
    failure:                        # failure states, kept preferentially when the dataset must evict
      fall_lookback_steps: 25       # the steps up to a fall (0.5 s at 50 Hz)
      max_lin_vel_error: 0.35       # m/s, smoothed |v_ref - v|_xy above which a state counts as failing
      max_yaw_rate_error: 0.5       # rad/s
      max_height_error: 0.06        # m
      error_ema_s: 0.5              # smoothing time constant of the tracking errors
      keep_fraction: 0.5            # share of the dataset failure segments may hold against eviction

  distill:                          # rsl-rl's Distillation parameters
    num_learning_epochs: 1
    gradient_length: 24
    learning_rate: 1.0e-3
    max_grad_norm: 1.0
    loss_type: mse
