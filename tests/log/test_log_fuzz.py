"""A few hundred mutated logs (seeded, so the same every run) through every log-reading command:
each ends in a result or one LogError, never a traceback or a hang. benchmarks/log_fuzz.py runs
the same harness on thousands of cases."""

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))

import log_fuzz  # noqa: E402


def test_mutated_logs_give_a_result_or_a_log_error_in_every_reading_command_never_a_traceback_or_a_hang(tmp_path):
    result = log_fuzz.fuzz(300, 19, 10.0, tmp_path, quiet=True, golden=True, every_plot=60, every_verify=1000)
    assert result["tracebacks"] == [] and result["hangs"] == []
    assert result["codes"][2] > 0 and result["codes"][0] > 0  # both refused and readable logs were made
