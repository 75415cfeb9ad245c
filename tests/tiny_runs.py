"""Overrides that make a training run tiny, shared by the tests that train one.

A tiny teacher runs its networks eager: compiling them (the teacher default) would cost more than one or two
iterations run. test_train.py has the one compiled tiny run.
"""

TINY_RUN = ["env.num_envs=8", "env.threads=1", "train.torch_threads=1", "train.eval_interval=0", "train.select=null"]
TINY_TEACHER = [*TINY_RUN, "train.runner.num_steps_per_env=8", "train.runner.torch_compile_mode=null"]
ONE_ITERATION = [*TINY_TEACHER, "train.max_iterations=1"]

# A suite of two short scenarios, a pass and a stop, for the tests that evaluate a tiny run.
TINY_SUITE = """
name: tiny
scenarios:
  - name: stand
    segments: [{primitive: stabilize, duration_s: 0.5}]
    pass: {position_error_m: 0.5}
  - name: step
    segments:
      - {primitive: approach, until: {distance_m: 0.05}, timeout_s: 0.6}
      - {primitive: stabilize, duration_s: 0.2}
"""
