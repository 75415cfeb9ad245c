"""push_response reads an evaluation's traces into per-push figures: the CoM's speed after a push, the steps until
the next one, and which push the robot fell from."""

import json

import numpy as np

from twist_lmo.push_response import main, push_responses


def synthetic_trace(end_s: float, touchdown_s: list[float]) -> dict[str, np.ndarray]:
    t = np.round(np.arange(0.02, end_s + 1e-9, 0.02), 2)
    com_x = np.where(t >= 3.0, 0.25 * np.clip(t - 3.0, 0.0, 0.5), 0.0)  # pushed at 3 s: 0.25 m/s for 0.5 s
    touch = np.isin(t, np.round(touchdown_s, 2)).astype(float)
    spin = np.where(np.isclose(t, 3.1) | np.isclose(t, 4.0), 1.5, 0.2)  # 1.5 rad/s 0.1 s after the push, and later
    return {"t": t, "com_x": com_x, "com_y": np.zeros_like(t), "torso_ang_vel": spin, "touchdowns": touch}


def test_each_push_is_measured_until_the_next_one_and_the_fall_is_charged_to_the_last():
    trace = synthetic_trace(7.0, [3.3, 3.6, 6.4, 7.0])  # falls at 7.0 s, 1 s after the second push
    first, second = push_responses(trace, interval_s=3.0, fell=True)
    assert 0.2 < first["com_speed"] < 0.26 and first["touchdowns"] == 2 and not first["fatal"]
    assert first["fall_after_s"] is None
    assert first["torso_spin"] == 1.5 and second["torso_spin"] == 0.2  # within the 0.2 s after the push only
    assert second["com_speed"] == 0.0 and second["touchdowns"] == 1 and second["fatal"]  # the falling tick not counted
    assert np.isclose(second["fall_after_s"], 1.0)
    assert np.isclose(first["first_step_s"], 0.3) and np.isclose(second["first_step_s"], 0.4)
    (quick,) = push_responses(synthetic_trace(3.1, []), interval_s=3.0, fell=True)  # down 0.1 s after the push
    assert quick["fatal"] and 0.15 < quick["com_speed"] < 0.26 and np.isclose(quick["fall_after_s"], 0.1)
    stood = push_responses(synthetic_trace(10.0, []), interval_s=3.0, fell=False)
    assert [r["push_s"] for r in stood] == [3.0, 6.0, 9.0] and not any(r["fatal"] for r in stood)
    assert all(r["first_step_s"] is None for r in stood)  # no step after any push


def test_a_folder_without_a_report_or_its_traces_is_a_clear_error(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "no report.json" in capsys.readouterr().err
    scenarios = {"push_force": {"per_seed": [{"fell": False}]}}
    report = {"first_seed": 0, "suites": {"sway_diagnostic": {"path": "cfg/suites/sway_diagnostic.yaml", "scenarios": scenarios}}}
    (tmp_path / "report.json").write_text(json.dumps(report))
    assert main([str(tmp_path), "--scenario", "push_force"]) == 2
    assert "push_force_seed0.csv is missing" in capsys.readouterr().err
