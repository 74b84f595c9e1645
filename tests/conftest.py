import signal

import numpy as np
import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Give the processes the tests start a default SIGINT, however pytest itself was started.

    A shell starts a background job (`cmd &`, nohup) with SIGINT ignored, and an ignored signal
    stays ignored in every child; Python then never raises KeyboardInterrupt, and the tests that
    press Ctrl-C on a run, a sweep or the viewer would wait in vain. A handled signal is reset
    to its default in a child, so handling it here is enough.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
