"""One Hydra pattern for every job: ``nser-<job> [overrides]`` (= ``python -m nser.<job>``).

Each job module defines ``run(cfg, out_dir) -> dict`` and a ``main`` that calls :func:`cli`
(the console command, ``--help``, the job's name) and, through Hydra, :func:`execute`. The job
writes into its Hydra run folder (``hydra.run.dir=DIR`` honoured) and ends by writing
``summary.json`` there; a :class:`~nser.core.errors.NserError` is printed as one paragraph and
the process exits with status 2 (no traceback for user mistakes). In a multirun the error is
recorded and the other jobs run (:class:`JobFailed`). The configs are found wherever nser is
installed (:func:`find_conf_dir`).
"""

from __future__ import annotations

import logging
import os
import platform
import signal
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from nser.core.errors import NserError
from nser.core.io import write_json
from nser.core.paths import CONF_DIR, find_conf_dir, git_commit  # noqa: F401  (the jobs' config folder)

log = logging.getLogger("nser")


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


def output_dir() -> Path:
    """The current Hydra run folder (the working directory outside Hydra)."""
    from hydra.core.hydra_config import HydraConfig

    # a config composed by Hydra's compose API (tests, in-process jobs) sets HydraConfig with no
    # run folder: that is the working directory too
    if not HydraConfig.initialized():
        return Path.cwd()
    runtime = HydraConfig.get().runtime
    if OmegaConf.is_missing(runtime, "output_dir"):
        return Path.cwd()
    return Path(runtime.output_dir)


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


class JobFailed(Exception):
    """A job of a multirun stopped on a user error. Raised (instead of exiting) so that Hydra
    records the job as failed and the sweeper goes on: the basic sweeper runs the other jobs,
    Optuna marks the trial FAIL (``max_failure_rate`` applies). Hydra prints only the message
    (a compact exception, no traceback)."""


def _compact_job_failed() -> type[Exception]:
    from hydra.errors import CompactHydraException

    class _JobFailed(JobFailed, CompactHydraException):
        pass

    return _JobFailed


_USER_ERRORS: list[str] = []  # user errors of the multirun jobs run in this process
_OTHER_ERRORS: list[str] = []  # and any other failures (bugs, interrupted libraries)


def in_multirun() -> bool:
    """True inside a job of a Hydra multirun (``-m``, a sweeper)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except (ImportError, ValueError):
        return False


def check_required(cfg: DictConfig) -> None:
    """A key the config leaves ``???`` (an experiment's required setting, e.g. fine-tuning's
    ``init_checkpoint``) must be given before any work starts."""
    from nser.core.errors import ConfigError

    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(
            f"{', '.join(missing)} must be set: the configuration leaves "
            f"{'it' if len(missing) == 1 else 'them'} required (???); give "
            + " ".join(f"{k}=VALUE" for k in missing)
            + " on the command line (the config file's comment says what it is)."
        )


def execute(name: str, cfg: DictConfig, run: Callable[[DictConfig, Path], dict]) -> Any:
    """Run a job body, write ``summary.json``, turn user errors into one clear paragraph.

    A user error (:class:`NserError`) ends a single run with exit status 2; inside a multirun it
    is recorded in the job's ``summary.json`` and raised as :class:`JobFailed`, so Hydra marks
    this job failed and runs the others. Any other exception is recorded the same way and
    propagates (its traceback is a bug to report).

    Returns the job's ``objective`` as a float: Hydra hands the task function's return value to
    its sweeper (``hparams_search=...`` optimises it)."""
    out = output_dir()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        from nser.app.schema import validate_config

        check_required(cfg)
        validate_config(cfg)  # types, ranges and finiteness of every key, before any work starts
        result = run(cfg, out) or {}
    except KeyboardInterrupt:  # Ctrl-C: one line (workers ignore SIGINT; the pool stops them)
        write_json(out / "summary.json", {"job": name, "status": "interrupted"})
        print(
            f"\nnser.{name}: interrupted; finished parts are kept, the same command resumes.\n",
            file=sys.stderr,
        )
        sys.exit(130)
    except NserError as exc:
        msg = " ".join(str(exc).split())
        write_json(out / "summary.json", {"job": name, "status": "error", "error": msg})
        if in_multirun():
            log.error("nser.%s: error: %s", name, msg)  # console and the job's log file
            _USER_ERRORS.append(msg)
            raise _compact_job_failed()(f"nser.{name}: error: {msg} (job folder {out})") from None
        print(f"\nnser.{name}: error: {msg}\n", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:
        write_json(
            out / "summary.json",
            {"job": name, "status": "error", "error": f"{type(exc).__name__}: {exc}"},
        )
        if in_multirun():
            _OTHER_ERRORS.append(f"{type(exc).__name__}: {exc}")
        raise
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


def command_name(name: str) -> str:
    """The console command of a job (``pyproject.toml`` [project.scripts])."""
    return f"nser-{name.replace('_', '-')}"


def _first_paragraph(doc: str | None) -> str:
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def _describe(path: Path) -> str:
    """The first comment line of a config file (after a ``# @package`` line): its one-line help."""
    try:
        for line in path.read_text().splitlines():
            text = line.strip()
            if text.startswith("#") and "@package" not in text:
                return text.lstrip("# ").strip()
            if text and not text.startswith("#"):
                break
    except OSError:
        pass
    return ""


def job_help(name: str, config_name: str, overrides: list[str], doc: str | None = None) -> str:
    """``--help`` of a job: what it does, how to call it, its config groups (the chosen option
    starred), the experiments, and its configuration composed with ``overrides``. Works where
    the job needs a choice it has not got yet (``experiment: ???``)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    cmd = command_name(name)
    lines = [f"{cmd}: {_first_paragraph(doc)}", ""]
    lines += [
        f"Usage: {cmd} [OVERRIDES]     (the same: python -m nser.{name} [OVERRIDES])",
        "  key=value sets a value, group=option picks a config of a group, +key=value adds a key;",
        "  -m key=a,b runs one job per value (a multirun); --cfg job prints the composed config;",
        f'  --hydra-help lists Hydra\'s own flags; tab completion: eval "$({cmd} -sc install=bash)"',
        "  (docs/cli.md).",
        "",
    ]
    GlobalHydra.instance().clear()
    with initialize_config_dir(CONF_DIR, version_base="1.3", job_name=name):
        loader = GlobalHydra.instance().config_loader()
        experiments = sorted(loader.get_group_options("experiment"))
        attempts = [list(overrides)]
        if experiments:  # for the groups of a job that needs an experiment it has not got yet
            attempts += [
                [*overrides, f"experiment={experiments[0]}"],
                [f"experiment={experiments[0]}"],
            ]
        attempts.append([])
        missing: str | None = None
        cfg = None
        for args in attempts:
            try:
                cfg = compose(config_name, overrides=args, return_hydra_config=True)
                break
            except Exception as exc:  # noqa: BLE001 - said in the help, then composed without
                missing = missing or " ".join(str(exc).split())
        choices = dict(cfg.hydra.runtime.choices) if cfg is not None else {}
        groups = sorted(g for g in choices if not g.startswith(("hydra/", "experiment_")))
        groups = [g.split("@")[0] for g in groups]
        if groups:
            lines.append("== Config groups (group=option; * the current choice) ==")
        for group in groups:
            opts = sorted(loader.get_group_options(group))
            chosen = "" if missing and group == "experiment" else str(choices.get(group))
            shown = [f"{o}*" if o == chosen else o for o in opts]
            lines.append(f"  {group}: {', '.join(shown)}")
        if "experiment" in groups:
            lines += ["", "== Experiments (experiment=NAME) =="]
            for opt in sorted(loader.get_group_options("experiment")):
                lines.append(f"  {opt}: {_describe(Path(CONF_DIR) / 'experiment' / f'{opt}.yaml')}")
        if groups:
            lines.append("")
        if missing is not None and "'experiment'" in missing:
            lines += ["== Configuration: choose experiment=NAME (above) to see it ==", ""]
        elif missing is not None:
            lines += [f"== Configuration: not composed ({missing}) ==", ""]
        else:
            from omegaconf import OmegaConf, open_dict

            with open_dict(cfg):
                del cfg["hydra"]
            lines += ["== Configuration (with the overrides given) ==", OmegaConf.to_yaml(cfg)]
    GlobalHydra.instance().clear()
    return "\n".join(lines)


def cli(name: str, run: Callable[[DictConfig, Path], dict], config_name: str | None = None) -> Any:
    """Entry point of ``nser-<name>`` / ``python -m nser.<name>``: Hydra over the job's config.

    ``--help`` prints :func:`job_help` (and exits 0); the Hydra job is named after the job (its
    log is ``<name>.log``); a multirun whose jobs failed on user errors exits with status 2."""
    import hydra

    argv = sys.argv[1:]
    if any(a in ("-h", "--help") for a in argv):
        rest = [a for a in argv if a not in ("-h", "--help") and not a.startswith("-")]
        doc = sys.modules[run.__module__].__doc__
        try:
            print(job_help(name, config_name or name, rest, doc))
            sys.stdout.flush()
        except BrokenPipeError:  # `nser-train --help | head`
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return None
    # +trainer.FLAG=v adds a Trainer flag or, when conf/trainer lists it, sets it (Hydra's ++)
    argv = ["+" + a if a.startswith("+trainer.") else a for a in argv]
    sys.argv[1:] = argv
    _precheck_run_dir(argv)
    # SIGTERM (a scheduler's kill, `timeout`) unwinds like Ctrl-C, so temporary files are removed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))

    def _main(cfg: DictConfig) -> Any:
        return execute(name, cfg, run)

    # Hydra names the job (hydra.job.name, the log file) after the task function's module
    _main.__module__ = f"nser.{name}"
    main = hydra.main(config_path=CONF_DIR, config_name=config_name or name, version_base="1.3")(
        _main
    )
    _USER_ERRORS.clear()
    _OTHER_ERRORS.clear()
    try:
        main()
    except SystemExit as exc:
        failed = len(_USER_ERRORS) + len(_OTHER_ERRORS)
        if exc.code == 1 and failed:  # Hydra's exit after a multirun with failed jobs
            print(
                f"\nnser.{name}: {failed} job(s) of the multirun failed ({len(_USER_ERRORS)} on a "
                "user error; each job folder's summary.json says why); the other jobs ran.\n",
                file=sys.stderr,
            )
            sys.exit(1 if _OTHER_ERRORS else 2)
        raise
    return None


def _die_with_parent(parent: int | None = None) -> None:
    """A worker ends when its parent (pid ``parent``, given by the parent: a worker still starting
    when its parent died is already an orphan) dies, ``kill -9`` included, instead of running on:
    ``PR_SET_PDEATHSIG`` on Linux, and a thread watching the parent's pid everywhere."""
    import threading

    parent = parent or os.getppid()
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="nser-parent-watch", daemon=True).start()


def init_worker(threads: int, parent: int | None = None) -> None:
    """Worker-process initialiser: share the cores (torch/OpenMP threads) instead of oversubscribing;
    leave Ctrl-C to the parent (it stops the pool: one message, no traceback per worker); end
    with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent)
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
        initargs=(worker_threads(workers), os.getpid()),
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
