"""Neural networks (nn.Modules), their losses and their LightningModules."""

from __future__ import annotations

from typing import Any


def count_parameters(model: Any) -> int:
    """Number of parameters of an nn.Module (the papers' "1.7M" and "1.93M")."""
    return int(sum(p.numel() for p in model.parameters()))
