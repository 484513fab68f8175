"""A smoke run of every benchmark at tiny sizes, so none rots: each must run to the end
and print its table (the figures themselves are not judged here)."""

import subprocess
import sys

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.timeout(400)

SMOKE = {
    "plan.py": ["--quick"],
    "stub.py": ["--seconds", "1", "--counts", "1"],
    "sim.py": ["--quick"],
    "receive.py": ["--seconds", "1", "--repeats", "1"],
    # the clean run only: test_fly flies the whole mission through 20 % loss and 100 ms
    "faults.py": ["--loss", "0", "--latency", "0", "--speed-factor", "8", "--duration", "3"],
    "fly.py": ["--counts", "3", "--seconds", "3", "--speed-factor", "8"],
    "profile_fly.py": ["--vehicles", "3", "--seconds", "4", "--wait", "5", "--sample", "2", "--speed-factor", "4",
                       "--top", "5"],
    "first_run.py": ["--here"],
    "sweep.py": ["--missions", "missions/scenarios/head_on.json", "--seeds", "2", "--duration", "5"],
    "web.py": ["--vehicles", "2", "--seconds", "2", "--speed-factor", "4", "--repeats", "1", "--client", "ws",
                "--no-baseline"],
}


def test_every_benchmark_has_a_smoke_run():
    assert set(SMOKE) == {p.name for p in (ROOT / "benchmarks").glob("*.py")}


@pytest.mark.parametrize("script", sorted(SMOKE))
def test_benchmark_smoke(script):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *SMOKE[script]], capture_output=True,
                         text=True, timeout=380, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "failed" not in out.stdout and " NO " not in out.stdout, out.stdout
    assert len(out.stdout.strip().splitlines()) >= 3, out.stdout
