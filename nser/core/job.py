"""One Hydra pattern for every job: ``python -m nser.<job> [overrides]``.

Each job module defines ``run(cfg, out_dir) -> dict`` and a Hydra ``main`` that calls
:func:`execute`. The job writes into its Hydra run folder (``hydra.run.dir=DIR`` honoured) and
ends by writing ``summary.json`` there; a :class:`~nser.core.errors.NserError` is printed as one
paragraph and the process exits with status 2 (no traceback for user mistakes).
"""

from __future__ import annotations

import logging
import os
import platform
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from nser.core.errors import NserError
from nser.core.io import write_json

log = logging.getLogger("nser")

CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")

# ``${nser.suffix:x}`` → "_x" (or "" for an empty x): folder names that depend on a choice
if not OmegaConf.has_resolver("nser.suffix"):
    OmegaConf.register_new_resolver("nser.suffix", lambda x: f"_{x}" if x else "")


def _mkdir(path: str) -> str:
    """``${nser.mkdir:DIR}`` → DIR, created: sqlite storage of a sweep lives in a folder that
    Hydra only creates when the first job starts."""
    Path(str(path)).mkdir(parents=True, exist_ok=True)
    return str(path)


if not OmegaConf.has_resolver("nser.mkdir"):
    OmegaConf.register_new_resolver("nser.mkdir", _mkdir)

# ``${nser.ifset:VALUE,A,B}`` → A when VALUE is set (not null/empty), else B: folder names
if not OmegaConf.has_resolver("nser.ifset"):
    OmegaConf.register_new_resolver(
        "nser.ifset", lambda value, a, b: a if value not in (None, "", "null") else b
    )


def git_commit() -> str | None:
    """The commit of the source tree, for provenance (None outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parents[2],
            capture_output=True,
            text=True,
            timeout=5,
        )
        return out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def output_dir() -> Path:
    """The current Hydra run folder (the working directory outside Hydra)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except (ImportError, ValueError):
        return Path.cwd()


def machine_info() -> dict[str, Any]:
    from nser.core.precision import native_bf16_cpu  # imports torch: only when asked

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "cpu": cpu,
        "native_bf16_cpu": native_bf16_cpu(),
    }


def objective_value(result: dict) -> float | None:
    """The job's ``objective`` as a float (what Hydra sweepers such as Optuna optimise)."""
    obj = result.get("objective")
    try:
        return float(obj) if obj is not None else None
    except (TypeError, ValueError):
        return None


def execute(name: str, cfg: DictConfig, run: Callable[[DictConfig, Path], dict]) -> Any:
    """Run a job body, write ``summary.json``, turn user errors into one clear paragraph.

    Returns the job's ``objective`` as a float: Hydra hands the task function's return value to
    its sweeper (``hparams_search=...`` optimises it)."""
    out = output_dir()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        result = run(cfg, out) or {}
    except NserError as exc:
        msg = " ".join(str(exc).split())
        print(f"\nnser.{name}: error: {msg}\n", file=sys.stderr)
        write_json(out / "summary.json", {"job": name, "status": "error", "error": msg})
        sys.exit(2)
    if int(result.get("global_rank", 0) or 0) != 0:
        return objective_value(result)  # a distributed worker: rank 0 writes the summary
    summary = {
        "job": name,
        "status": "ok",
        "elapsed_s": round(time.perf_counter() - t0, 3),
        "output_dir": str(out),
        "git_commit": git_commit(),
        **result,
    }
    write_json(out / "summary.json", summary)
    log.info("summary written to %s", out / "summary.json")
    return objective_value(result)


def _override_value(arg: str) -> str | None:
    """The value of ``key=value`` as Hydra parses it (quotes removed), or None if it does not parse."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        value = OverridesParser.create().parse_override(arg).value()
    except Exception:  # noqa: BLE001 - Hydra itself reports the syntax error
        return None
    return value if isinstance(value, str) else None


def _precheck_run_dir(argv: list[str]) -> None:
    """Hydra creates ``hydra.run.dir`` before the job starts; check it first for a clear message."""
    for arg in argv:
        if arg.startswith("hydra.run.dir="):
            value = _override_value(arg)
            if value is None or "${" in value:  # Hydra reports bad syntax; it resolves ${...}
                continue
            path = Path(value)
            try:
                path.mkdir(parents=True, exist_ok=True)
                probe = path / f".nser-write-test-{os.getpid()}"
                probe.write_text("")
                probe.unlink()
            except OSError as exc:
                print(
                    f"\nerror: the output folder {path} cannot be created or written ({exc.strerror}: "
                    f"{exc.filename}); choose another with hydra.run.dir=DIR.\n",
                    file=sys.stderr,
                )
                sys.exit(2)


def cli(name: str, run: Callable[[DictConfig, Path], dict], config_name: str | None = None) -> Any:
    """Entry point of ``python -m nser.<name>``: Hydra over ``conf/<config_name>.yaml``."""
    import hydra

    _precheck_run_dir(sys.argv[1:])
    # SIGTERM (a scheduler's kill, `timeout`) unwinds like Ctrl-C, so temporary files are removed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))

    @hydra.main(config_path=CONF_DIR, config_name=config_name or name, version_base="1.3")
    def _main(cfg: DictConfig) -> Any:
        return execute(name, cfg, run)

    return _main()


def init_worker(threads: int) -> None:
    """Worker-process initialiser: share the cores (torch/OpenMP threads) instead of oversubscribing."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:
        pass


def worker_threads(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(1, workers))


def parallel(
    fn: Callable, tasks: list[tuple], workers: int, on_result: Callable[[tuple, Any], None]
) -> None:
    """Run ``fn(*task)`` for every task in spawned worker processes (one thread share each).

    On an interruption (Ctrl-C, SIGTERM) pending tasks are cancelled and the workers terminated,
    so no orphan keeps writing after the job has stopped; finished tasks stay done (resume).
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    pool = ProcessPoolExecutor(
        workers,
        mp_context=get_context("spawn"),
        initializer=init_worker,
        initargs=(worker_threads(workers),),
    )
    try:
        futs = {pool.submit(fn, *t): t for t in tasks}
        for fut in as_completed(futs):
            on_result(futs[fut], fut.result())
    except BaseException:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def to_container(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
