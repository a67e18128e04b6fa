"""Image-based visual servoing: interaction matrices, control laws, PCMD conversion (pure numpy)."""

from nser.ibvs.commands import CommandConfig, pcmd_to_velocity, to_pcmd
from nser.ibvs.interaction import (
    DEPTH_MODELS,
    constant_depth,
    full_interaction,
    point_depths,
    reduced_interaction,
)
from nser.ibvs.law import (
    ControlStep,
    GainSchedule,
    IBVSController,
    IBVSOutput,
    classical_ibvs,
    condition_number,
    reduced_ibvs,
)

__all__ = [
    "DEPTH_MODELS",
    "CommandConfig",
    "ControlStep",
    "GainSchedule",
    "IBVSController",
    "IBVSOutput",
    "classical_ibvs",
    "condition_number",
    "constant_depth",
    "full_interaction",
    "pcmd_to_velocity",
    "point_depths",
    "reduced_ibvs",
    "reduced_interaction",
    "to_pcmd",
]
