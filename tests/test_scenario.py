"""Scenario scoring: touchdowns after a stop are counted per rest period, so each stop of a multi-stop scenario is
held to the per-stop limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twist_lmo.config import load_config
from twist_lmo.env import LmoEnv, command_spec
from twist_lmo.eval import push_rows
from twist_lmo.scenario import RobotSample, ScenarioPlayer, extra_touchdowns
from twist_lmo.suite import SuiteError, load_suite, require_distinct_names

TWO_STOPS = """
name: two_stops
scenarios:
  - name: walk_stop_walk_stop
    segments:
      - {u: [1, 0, 0, stand], duration_s: 1}
      - {primitive: stabilize, duration_s: 2}
      - {u: [1, 0, 0, stand], duration_s: 1}
      - {primitive: stabilize, duration_s: 2}
    pass: {extra_touchdowns: 2}
"""


def test_extra_touchdowns_is_the_most_in_one_rest_period():
    at_rest = np.array([1, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    touch = np.array([1, 2, 5, 5, 0, 1, 1, 9, 3])
    assert extra_touchdowns(touch, at_rest) == 3  # periods: 3, 2, 3; the moving ticks (5, 5, 9) do not count
    assert extra_touchdowns(touch, np.zeros(9, bool)) == 0
    assert extra_touchdowns(touch, np.ones(9, bool)) == int(touch.sum())


def test_two_stops_with_two_touchdowns_each_pass_and_three_after_one_fail(tmp_path):
    path = tmp_path / "two_stops.yaml"
    path.write_text(TWO_STOPS)
    spec = command_spec(load_config("teacher"))
    scenario = load_suite(path, spec).scenarios[0]

    def play(touchdowns_at_rest_per_tick_index: dict[int, int]) -> tuple[bool, dict]:
        p = ScenarioPlayer(scenario, spec, np.zeros(2), 0.0)
        k = 0
        while not p.done:
            p.command()
            n = touchdowns_at_rest_per_tick_index.get(k, 0)
            p.observe(RobotSample(np.zeros(2), 0.0, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), n, False))
            k += 1
        m = p.metrics()
        return p.passed(m)[0], m

    # ticks at 50 Hz: the stops rest from about tick 75 to 150 and from about tick 225 to the end (300)
    ok, m = play({120: 1, 140: 1, 280: 2})
    assert ok and m["extra_touchdowns"] == 2  # 4 touchdowns at rest in all, at most 2 after either stop
    ok, m = play({120: 1, 130: 1, 140: 1, 280: 1})
    assert not ok and m["extra_touchdowns"] == 3


def test_odometry_drift_is_the_final_gap_between_the_odometry_and_the_base(tmp_path):
    path = tmp_path / "two_stops.yaml"
    path.write_text(TWO_STOPS)
    spec = command_spec(load_config("teacher"))
    scenario = load_suite(path, spec).scenarios[0]

    def play(drift_per_tick) -> tuple[dict, int]:
        """The base walks 1 cm a tick; the odometry drifts from it by ``drift_per_tick`` a tick (None: unknown)."""
        p = ScenarioPlayer(scenario, spec, np.zeros(2), 0.0)
        k = 0
        while not p.done:
            p.command()
            k += 1
            xy = np.array([0.01 * k, 0.0])
            odometry = None if drift_per_tick is None else xy + k * np.asarray(drift_per_tick)
            p.observe(RobotSample(xy, 0.0, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), 0, False, odometry))
        return p.metrics(), k

    m, ticks = play([3e-4, -4e-4])
    assert ticks == 300 and abs(m["odometry_drift_m"] - 300 * 5e-4) < 1e-9  # the final gap, not the path's
    assert np.isnan(play(None)[0]["odometry_drift_m"])  # a sim2sim planner does not see the controller's odometry


def test_a_threshold_on_an_unmeasured_metric_fails_and_says_why(tmp_path):
    path = tmp_path / "drift.yaml"
    path.write_text(TWO_STOPS.replace("pass: {extra_touchdowns: 2}", "pass: {odometry_drift_m: 0.1}"))
    spec = command_spec(load_config("teacher"))
    p = ScenarioPlayer(load_suite(path, spec).scenarios[0], spec, np.zeros(2), 0.0)
    while not p.done:
        p.command()
        p.observe(RobotSample(np.zeros(2), 0.0, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), 0, False))
    ok, failures = p.passed(p.metrics())
    assert not ok and failures == ["odometry_drift_m not measured here, so its threshold 0.1 cannot be checked"]


STOP_THEN_MOVE = """
name: overshoot
scenarios:
  - name: forward_then_turn_then_forward
    segments:
      - {primitive: approach, until: {distance_m: 1.0}, timeout_s: 10}
      - {primitive: turn_to_target, sign: 1, until: {heading_deg: 90}, timeout_s: 10}
      - {primitive: stabilize, duration_s: 1}
      - {primitive: approach, duration_s: 1}
"""


def test_overshoot_is_watched_after_the_stop_until_the_axis_moves_again(tmp_path):
    """The robot runs 0.1 m past the forward goal while the turn segment plays, turns 0.2 rad past 90 degrees, and
    then walks on under the final timed forward segment: only the passes of the stopped goals count."""
    path = tmp_path / "overshoot.yaml"
    path.write_text(STOP_THEN_MOVE)
    spec = command_spec(load_config("teacher"))
    p = ScenarioPlayer(load_suite(path, spec).scenarios[0], spec, np.zeros(2), 0.0)
    x, yaw = 0.0, 0.0
    while not p.done:
        u = p.command().u
        if p.seg_index == 0 or x < 1.1:
            x += 0.01
        if p.seg_index == 1 or (yaw > 0 and yaw < np.pi / 2 + 0.2):
            yaw = min(yaw + 0.01, np.pi / 2 + 0.2)
        if p.seg_index == 3:
            x += 0.01 * u[0]  # walks on: the forward goal is no longer watched
        p.observe(RobotSample(np.array([x, 0.0]), yaw, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), 0, False))
    m = p.metrics()
    assert x > 1.3  # it did walk on in the last segment
    assert abs(m["overshoot_m"] - 0.1) < 0.011
    assert abs(m["overshoot_rad"] - 0.2) < 0.011


TURN_THEN_STAND = """
name: drift
scenarios:
  - name: turn_then_stand
    segments:
      - {primitive: turn_to_target, sign: 1, until: {heading_deg: 90}, timeout_s: 10}
      - {primitive: stabilize, duration_s: 1}
"""


def test_the_final_position_error_splits_along_and_across_the_goal_heading(tmp_path):
    """Facing +y after the turn, the robot ends 0.1 m along +x and 0.2 m along -y of its spot: 0.2 m short of it
    along the goal's heading (+y) and 0.1 m off to its right (-x is the goal frame's left)."""
    path = tmp_path / "drift.yaml"
    path.write_text(TURN_THEN_STAND)
    spec = command_spec(load_config("teacher"))
    p = ScenarioPlayer(load_suite(path, spec).scenarios[0], spec, np.zeros(2), 0.0)
    yaw = 0.0
    while not p.done:
        p.command()
        yaw = min(yaw + 0.01, np.pi / 2)
        p.observe(RobotSample(np.array([0.1, -0.2]), yaw, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), 0, False))
    m = p.metrics()
    assert abs(p.goal_yaw - np.pi / 2) < 1e-9
    assert abs(m["position_error_forward_m"] - 0.2) < 1e-9 and abs(m["position_error_left_m"] - 0.1) < 1e-9
    assert abs(np.hypot(m["position_error_forward_m"], m["position_error_left_m"]) - m["position_error_m"]) < 1e-9


def test_every_shipped_suite_loads_with_distinct_names():
    """A typo in a shipped suite (a key, a primitive, a clip) fails here, not in the middle of a training's eval."""
    spec = command_spec(load_config("env"))
    paths = sorted(Path("cfg/suites").glob("*.yaml"))
    assert {p.stem for p in paths} >= {"lmo_basic", "wbvla_table3", "sway_diagnostic"}
    suites = [load_suite(p, spec) for p in paths]
    require_distinct_names(suites)  # (each suite's own scenario names are checked by load_suite)
    assert all(suite.scenarios for suite in suites)


def test_a_push_lands_on_its_scenarios_body_and_a_bad_push_is_refused(tmp_path):
    """push_site.yaml: the same pushes (one seed, one player) on the torso and on the pelvis; the eval routes each
    row's wrench to its scenario's body and zeroes the other's."""
    spec = command_spec(load_config("env"))
    torso, pelvis = load_suite("cfg/suites/push_site.yaml", spec).scenarios
    players = [ScenarioPlayer(sc, spec, np.zeros(2), 0.0, seed=3) for sc in (torso, pelvis)]
    for _ in range(int(3.0 / spec.dt) + 2):  # to the first push, 3 s in
        wrench = np.stack([p.command().wrench for p in players])
        for p in players:
            p.observe(RobotSample(np.zeros(2), 0.0, 0.0, 0.0, spec.stand_height, np.zeros(2), np.zeros(3), 0, False))
    assert np.hypot(*wrench[0, :2]) >= 75 and np.array_equal(wrench[0], wrench[1])
    env = LmoEnv(load_config("env", ["env.threads=1"]), num_envs=2)
    r, xfrc = env.robot, env.batch.bind("xfrc_applied")
    for body, rows in push_rows(env, [torso, pelvis]).items():
        env.set_wrench(np.arange(2), body, wrench * rows[:, None])
    assert np.array_equal(xfrc[0, r.torso_body_id], wrench[0]) and not xfrc[0, r.pelvis_body_id].any()
    assert np.array_equal(xfrc[1, r.pelvis_body_id], wrench[1]) and not xfrc[1, r.torso_body_id].any()
    assert set(push_rows(env, [torso])) == {r.torso_body_id}  # no pelvis row: its wrench is never written
    for pushes, message in (("{force_n: 150, interval_s: 3, where: pelvis}", "unknown keys \\['where'\\]"),
                            ("{force_n: 150, interval_s: 3, body: head}", "pushes.body must be one of")):
        path = tmp_path / "bad.yaml"
        path.write_text(f"name: bad\nscenarios:\n  - name: s\n    pushes: {pushes}\n    segments: [{{primitive: stabilize, duration_s: 1}}]\n")
        with pytest.raises(SuiteError, match=message):
            load_suite(path, spec)
