"""comms/jit.py: a kernel's numba cache also checks the files of the kernels it calls."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(tmp_path: Path) -> str:
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    script = "import outer; print(outer.twice(1.0), outer.twice.stats.cache_hits.total())"
    return subprocess.run([sys.executable, "-c", script], env=env, cwd=tmp_path, check=True,
                          capture_output=True, text=True).stdout.split()


def test_a_change_in_a_called_file_invalidates_the_cache(tmp_path):
    (tmp_path / "inner.py").write_text(textwrap.dedent("""
        from comms.jit import kernel

        @kernel
        def plus(x):
            return x + 1.0
    """))
    (tmp_path / "outer.py").write_text(textwrap.dedent("""
        import inner
        from comms.jit import kernel
        from inner import plus

        @kernel(depends=(inner,))
        def twice(x):
            return 2.0 * plus(x)
    """))
    assert run(tmp_path) == ["4.0", "0"]  # compiled
    assert run(tmp_path) == ["4.0", "1"]  # from the cache
    (tmp_path / "inner.py").write_text((tmp_path / "inner.py").read_text().replace("1.0", "2.0"))
    assert run(tmp_path) == ["6.0", "0"]  # the cached twice() is stale: compiled again


def test_numba_is_imported_without_scipy_linalg():
    script = ("import sys; from comms import jit; from world import arena; "
              "arena.point_segment_distance(0.0, 0.0, 1.0, 0.0, 1.0, 1.0); "
              "print('scipy.linalg' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         check=True, capture_output=True, text=True).stdout.strip()
    assert out == "False"
