"""Shared fixtures: configs loaded from conf/ and small twins (tiny resolutions keep tests fast)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def load_conf(group: str, name: str) -> dict:
    return OmegaConf.to_container(OmegaConf.load(CONF / group / f"{name}.yaml"), resolve=True)


@pytest.fixture(scope="session")
def sim_cfg() -> dict:
    return load_conf("sim", "twin")


@pytest.fixture(scope="session")
def camera_cfg() -> dict:
    return load_conf("camera", "anafi")


@pytest.fixture(scope="session")
def drone_cfg() -> dict:
    return load_conf("drone", "anafi")


@pytest.fixture(scope="session")
def twin(sim_cfg, camera_cfg):
    from nser.sim.twin import Twin

    t = Twin(sim_cfg, camera_cfg, quality="low")
    yield t
    t.close()


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op thread: on a shared 2-core machine spinning OpenMP threads cost 5-10×."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(autouse=True)
def _no_hydra_state_between_tests():
    """A test that composes a config leaves Hydra's globals set (its overrides, a run folder of
    '???'); the next test must not see them."""
    yield
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    GlobalHydra.instance().clear()
    HydraConfig.instance().cfg = None


@pytest.fixture(autouse=True)
def _signal_handlers_restored():
    """Lightning answers a KeyboardInterrupt during fit by ignoring SIGINT for good (then
    exits): a test that interrupts a training in-process must not leave that to the next."""
    nums = (signal.SIGINT, signal.SIGTERM)
    before = {n: signal.getsignal(n) for n in nums}
    yield
    for n, handler in before.items():
        if signal.getsignal(n) is not handler:
            signal.signal(n, handler)


PROCESS_NAMES = {"run_job", "subprocess", "Popen", "check_output"}


def pytest_collection_modifyitems(config, items):
    """Tests that start a job process belong to the ``e2e`` tier, whatever file they are in.

    The default run (``python -m pytest``) is the fast in-process tier; CI runs every tier.
    A test is in the e2e tier when its body calls :func:`run_job` or the subprocess module.
    """
    for item in items:
        code = getattr(getattr(item, "function", None), "__code__", None)
        if code is not None and PROCESS_NAMES & set(code.co_names):
            item.add_marker(pytest.mark.e2e)


if str(ROOT / "tests") not in sys.path:
    sys.path.insert(0, str(ROOT / "tests"))


def run_job(job: str, *overrides: str, timeout: int = 600) -> subprocess.CompletedProcess:
    """Run ``python -m nser.<job> overrides...`` as a user would; returns the completed process."""
    env = dict(os.environ)
    env.setdefault("HYDRA_FULL_ERROR", "0")
    return subprocess.run(
        [sys.executable, "-m", f"nser.{job}", *overrides],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
