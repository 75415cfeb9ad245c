"""Overrides that make a training run tiny, shared by the tests that train one.

A tiny teacher runs its networks eager: compiling them (the teacher default) would cost more than one or two
iterations run. test_train.py has the one compiled tiny run.
"""

TINY_RUN = ["env.num_envs=8", "env.threads=1", "train.torch_threads=1", "train.eval_interval=0"]
TINY_TEACHER = [*TINY_RUN, "train.runner.num_steps_per_env=8", "train.runner.torch_compile_mode=null"]
ONE_ITERATION = [*TINY_TEACHER, "train.max_iterations=1"]
