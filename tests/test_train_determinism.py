"""Training on the CPU is reproducible: the same seed gives bit-identical student weights."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from test_student import write_frames

from nser.data.student_data import StudentDataModule
from nser.models.student import StudentModule


def _train(table: Path, seed: int) -> dict[str, torch.Tensor]:
    import lightning as L

    L.seed_everything(seed, verbose=False)
    dm = StudentDataModule(
        [table], bounds="computed", batch_size=6, num_workers=0, copies=2, seed=seed,
        val_label_tables=[table], image_size=64,
    )  # fmt: skip
    model = StudentModule(arch="student_fast", bounds=dm.bounds.to_dict(), image_size=64)
    trainer = L.Trainer(
        max_epochs=2,
        num_sanity_val_steps=0,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        deterministic=False,  # as conf/trainer/cpu.yaml: reproducible on the CPU all the same
    )
    trainer.fit(model, datamodule=dm)
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


@pytest.mark.slow
def test_student_training_is_bit_for_bit_on_the_cpu(tmp_path: Path) -> None:
    table = write_frames(tmp_path / "frames")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a, b, c = _train(table, 0), _train(table, 0), _train(table, 1)
    finally:
        torch.set_num_threads(threads)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)  # same seed: identical weights
    assert not all(torch.equal(a[k], c[k]) for k in a)  # another seed: another training
