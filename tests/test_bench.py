"""``python -m twist_lmo.bench train`` on a tiny run: both rates, and the loop's time split consistently (the physics
within the collection)."""

from twist_lmo import bench
from tiny_runs import TINY_TEACHER


def test_bench_train_splits_the_loop_it_timed_into_collection_and_update():
    iterations = 2
    r = bench.bench_train(num_envs=8, threads=1, iterations=iterations, overrides=TINY_TEACHER)
    assert r["num_envs"] == 8 and r["threads"] == 1 and r["iterations"] == iterations
    assert r["train_steps_per_s"] > 0 and r["raw_physics_steps_per_s"] > 0
    assert abs(r["collection_share"] + r["update_share"] - 1) <= 0.002
    per_iteration = r["collection_s_per_iteration"] + r["update_s_per_iteration"]
    assert r["collection_s_per_iteration"] > 0 and r["update_s_per_iteration"] > 0
    # the halves are parts of the timed loop: together they cannot take longer than the wall clock it measured
    wall_s_per_iteration = 8 * 8 / r["train_steps_per_s"]  # TINY_TEACHER: 8 envs x 8 steps per iteration
    assert per_iteration <= wall_s_per_iteration * 1.01 + 0.002
    # the physics is a part of the collection, and its rate counts the same env steps
    assert 0 < r["physics_s_per_iteration"] <= r["collection_s_per_iteration"] * 1.01 + 0.002
    assert r["training_physics_steps_per_s"] >= r["train_steps_per_s"]
