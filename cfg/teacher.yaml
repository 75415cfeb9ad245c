# LMO teacher: PPO (rsl-rl-lib 6.1) on policy + privileged observations. Extends cfg/env.yaml.
base: env
train:
  seed: 1
  torch_threads: 0                  # 0 = torch's default (all cores)
  max_iterations: 100000
  max_minutes: 60                   # wall-clock stop; the usual way to bound a run on 2 cores
  kl_anneal: null                   # or {from: 0.8, desired_kl: 0.002}: from that share of the run (of max_minutes, else
                                    #   of the iterations) PPO's desired_kl falls linearly to this value at the end, so the
                                    #   adaptive learning rate shrinks and the last checkpoint is a settled one. Off: with
                                    #   {from: 0.85, desired_kl: 0.002}, t41 and t42 (session 24) passed +15 and -3 lmo_basic
                                    #   runs of 70 from their last checkpoint before it to the final one (docs/teacher.md)
  select:                           # the run ends by running the suite on its last checkpoints, on validation seeds 1000..
    checkpoints: 6                  #   that no evaluation uses, and hands the best on in selected.json (eval, export and
    seeds: 10                       #   students take it): t43's last six checkpoints passed 56-66 of 70 lmo_basic runs
    suite: cfg/suites/lmo_basic.yaml  # (10 seeds), ranked nearly alike by ten other seeds (twist_lmo/selection.py,
    reserve_minutes: 2.0            #   docs/teacher.md session 26). Its time comes out of max_minutes. null: the latest
  eval_interval: 100                # iterations between suite evaluations during training (0 = off)
  eval_suite: cfg/suites/lmo_basic.yaml
  eval_seeds: 1
  runner:                           # passed to rsl_rl's OnPolicyRunner as is
    num_steps_per_env: 24
    save_interval: 20
    check_for_nan: true
    logger: tensorboard
    # torch.compile of actor and critic (rsl-rl; the checkpoints hold the plain modules): on the 2-core AVX2 host
    # +16 % loop rate (bench train, alternating, idle), and t26 with it 836 iterations in 60 min (docs/teacher.md).
    # Needs a C++ compiler on CPU, triton on CUDA; null runs eager.
    torch_compile_mode: default
    obs_groups:
      actor: [policy, privileged]
      critic: [policy, privileged]
    actor:
      class_name: MLPModel
      hidden_dims: [256, 128, 128]
      activation: elu
      obs_normalization: true
      distribution_cfg: {class_name: GaussianDistribution, init_std: 0.5}
    critic:
      class_name: MLPModel
      hidden_dims: [256, 128, 128]
      activation: elu
      obs_normalization: true
    algorithm:
      class_name: twist_lmo.ppo:LmoPPO  # rsl-rl's PPO, minus the actor pass its symmetry extension makes only to log
      # bf16 autocast (rsl-rl's use_mixed_precision) with 3 epochs runs the loop at 0.63 of raw physics (these fp32
      # 5 epochs: 0.43), but its 60-min teacher t14 passed 14/21 lmo_basic seeds against t12's 17/21; with these 5
      # epochs it cuts the update's time by 40 % on an AVX-512-BF16 host; its teacher t46 (1,443 iterations) passed
      # 126/140 lmo_basic runs, inside the fp32 runs' 125-132, walking 20 % slow (docs/teacher.md, session 27)
      use_mixed_precision: false
      num_learning_epochs: 5
      num_mini_batches: 4
      clip_param: 0.2
      gamma: 0.99
      lam: 0.95
      value_loss_coef: 1.0
      entropy_coef: 0.003
      learning_rate: 1.0e-3
      max_grad_norm: 1.0
      schedule: adaptive
      desired_kl: 0.01
      # Left-right mirror augmentation (rsl-rl's symmetry extension with twist_lmo's mirror rules), on since session 5:
      # t12 with it passed 17/21 lmo_basic seeds in 60 min, t11 without 14/21 (docs/teacher.md). It doubles the
      # update's batch; rsl-rl refuses it for recurrent models (pass train.runner.algorithm.symmetry_cfg=null).
      symmetry_cfg: {use_data_augmentation: true, data_augmentation_func: "twist_lmo.mdp.symmetry:mirror_augment"}
