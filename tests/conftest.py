"""Shared fixtures. Runs go to a temporary logs folder (TWIST_LMO_LOGS is read when twist_lmo.runs is imported)."""

import os
import tempfile

os.environ.setdefault("TWIST_LMO_LOGS", tempfile.mkdtemp(prefix="twist_lmo_test_logs_"))

import pytest  # noqa: E402

from twist_lmo.config import load_config  # noqa: E402
from tiny_runs import TINY_SUITE  # noqa: E402


@pytest.fixture
def cfg():
    return load_config("env", ["env.threads=1"])


@pytest.fixture
def teacher_cfg():
    return load_config("teacher", ["env.threads=1"])


@pytest.fixture
def tiny_suite(tmp_path):
    """tiny_runs.TINY_SUITE written to a file: its path."""
    p = tmp_path / "tiny.yaml"
    p.write_text(TINY_SUITE)
    return p


@pytest.fixture
def refused_before_writing(capsys):
    """``run(expid, *overrides)``: the teacher stage on those overrides exits 2 and writes no run folder; returns
    its stderr, for the test to find the message in."""
    from twist_lmo import train  # noqa: PLC0415
    from twist_lmo.runs import run_dir  # noqa: PLC0415

    def run(expid: str, *overrides: str) -> str:
        assert train.main([expid, "cpu", *overrides, "--fresh"]) == 2
        assert not run_dir(expid).exists()
        return capsys.readouterr().err

    return run
