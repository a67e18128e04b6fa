"""Run a job in this process as ``python -m nser.<job> overrides...`` would (fast tests).

The config is composed with Hydra's compose API and handed to the job's ``execute`` with the
working directory set to the run folder (outside a Hydra app the run folder is the working
directory), so a test sees the exit status, the message and what the job wrote where.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from nser.app.job import CONF_DIR, execute


def compose_job(job: str, *overrides: str):
    GlobalHydra.instance().clear()
    with initialize_config_dir(CONF_DIR, version_base="1.3", job_name=job):
        return compose(job, overrides=list(overrides))


def run_in_process(job: str, out: Path, *overrides: str, config: str | None = None) -> int:
    """Run job ``job`` into folder ``out``; returns its exit status (0, or 2 on a user error)."""
    cfg = compose_job(config or job, *overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    old = os.getcwd()
    os.chdir(out)
    try:
        execute(job, cfg, importlib.import_module(f"nser.{job}").run)
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        os.chdir(old)
        GlobalHydra.instance().clear()
        _repoint_stream_handlers()
    return 0


def _repoint_stream_handlers() -> None:
    """Log handlers made during the job (a library's, at its first import) write to the test's
    captured stderr, which closes with the test: point them at the real stderr instead."""
    loggers = [logging.getLogger(), *logging.Logger.manager.loggerDict.values()]
    for lg in loggers:
        for h in getattr(lg, "handlers", []):
            if (
                type(h) is logging.StreamHandler
                and h.stream in (sys.stderr, sys.stdout)
                and h.stream not in (sys.__stderr__, sys.__stdout__)
            ):
                h.setStream(sys.__stderr__)
