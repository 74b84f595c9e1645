"""shared/jit.py: a kernel's numba cache also checks the files of the kernels it calls."""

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
        from swarmevo.shared.jit import kernel

        @kernel
        def plus(x):
            return x + 1.0
    """))
    (tmp_path / "outer.py").write_text(textwrap.dedent("""
        import inner
        from swarmevo.shared.jit import kernel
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
    script = ("import sys; from swarmevo.shared import jit; from swarmevo.world import arena; "
              "arena.point_segment_distance(0.0, 0.0, 1.0, 0.0, 1.0, 1.0); "
              "print('scipy.linalg' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         check=True, capture_output=True, text=True).stdout.strip()
    assert out == "False"


def test_a_kernel_called_by_address_runs_passes_its_exception_on_and_checks_the_types(tmp_path,
                                                                                      monkeypatch):
    import numpy as np
    import pytest
    from numba.core.errors import TypingError

    (tmp_path / "by_address.py").write_text(textwrap.dedent("""
        import numpy as np
        from numba import types

        from swarmevo.shared import jit
        from swarmevo.shared.jit import kernel

        SIGNATURE = (types.float64[::1], types.int64)
        call = jit.caller(SIGNATURE)

        @kernel
        def add_one(out, k):
            out[k] += 1.0

        @kernel
        def divide(out, k):
            out[k] = 1.0 / k

        @kernel
        def run(addresses, out):
            for a in range(addresses.shape[0]):
                call(addresses[a], (out, a))

        @kernel
        def run_wrongly(addresses, out):
            call(addresses[0], (out, 1.0))
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    import by_address as m
    from swarmevo.shared import jit
    addresses = np.array([jit.address(k, m.SIGNATURE) for k in (m.add_one, m.add_one)])
    out = np.zeros(2)
    m.run(addresses, out)
    assert out.tolist() == [1.0, 1.0]
    with pytest.raises(ZeroDivisionError):  # divide(out, 0) raises, and run passes it on
        m.run(np.array([jit.address(m.divide, m.SIGNATURE)]), out)
    with pytest.raises(TypingError, match="are not of the types"):
        m.run_wrongly(addresses, out)
