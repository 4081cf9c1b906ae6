import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    """Every test compiles into one cache of the session's own, never into ~/.cache/hilo; auto does not compile."""
    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))
    monkeypatch.delenv("HILO_CACHE", raising=False)
    # solver auto compiles runs of 100 steps and more; a cold cache in CI would cost minutes (2-15 s a spec), and
    # a compiled step takes the same SQP iterations: tests/test_solver_auto.py lifts this where it compiles
    monkeypatch.setenv("HILO_COMPILE", "0")


@pytest.fixture(scope="session")
def qp():
    """The condensed QP of problems/lateral_car_hil.yaml, the embedded tests' common problem."""
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.loop.problem import load_problem

    return condense_controller(load_problem(Path(__file__).resolve().parent.parent / "problems" /
                                            "lateral_car_hil.yaml"))
