"""Every job composes with every preset, and the train job with every experiment × preset, and
each composed configuration resolves and passes the validation table: no broken combination is
left for a user to find."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nser.app.job import CONF_DIR
from nser.app.schema import validate_config

CONF = Path(CONF_DIR)
JOBS = sorted(p.stem for p in CONF.glob("*.yaml"))
PRESETS = sorted(p.stem for p in (CONF / "preset").glob("*.yaml"))
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))


def _compose(job: str, overrides: list[str]) -> dict:
    with initialize_config_dir(str(CONF), version_base="1.3", job_name=job):
        cfg = compose(config_name=job, overrides=overrides, return_hydra_config=False)
    # required keys (???) stay unset: a job refuses them at start, by name
    return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)


def _validate(cfg: dict) -> None:
    validate_config(OmegaConf.create(cfg))


def test_the_tables_are_not_empty():
    assert {"train", "evaluate", "pipeline", "generate"} <= set(JOBS)
    assert {"quick", "paper"} <= set(PRESETS) and len(EXPERIMENTS) >= 4


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("job", [j for j in JOBS if j != "train"])
def test_every_job_composes_with_every_preset(job, preset):
    cfg = _compose(job, [f"preset={preset}"] if _has_preset(job) else [])
    _validate(cfg)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_with_every_preset(experiment, preset):
    cfg = _compose("train", [f"experiment={experiment}", f"preset={preset}"])
    assert cfg["experiment_name"] == experiment and cfg["task"]
    _validate(cfg)


def _has_preset(job: str) -> bool:
    defaults = OmegaConf.load(CONF / f"{job}.yaml").get("defaults", [])
    return any(
        isinstance(d, str)
        and d.startswith("preset")
        or (not isinstance(d, str) and any(str(k).lstrip("/").startswith("preset") for k in d))
        for d in defaults
    )


def test_documented_dict_overrides_compose():
    """The benchmark's throughput overrides as docs/benchmark.md writes them (a dict given on the
    command line replaces the null default; an empty dict in struct mode refused its keys)."""
    cfg = _compose(
        "benchmark",
        [
            "benchmark.throughput.perception={runtime: openvino, window: {enabled: true}}",
            "benchmark.throughput.student={runtime: openvino, precision: bf16}",
        ],
    )
    tp = cfg["benchmark"]["throughput"]
    assert tp["perception"] == {"runtime": "openvino", "window": {"enabled": True}}
    assert tp["student"] == {"runtime": "openvino", "precision": "bf16"}
    _validate(cfg)
