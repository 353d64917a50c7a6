"""Human->robot image translation (paper §III-A): CycleGAN, its TorchRL transform,
identity/oracle translators, instruction images and the fidelity metric."""

from avid_rl.translation.fidelity import fidelity_report, l1_error, psnr
from avid_rl.translation.instructions import (
    approach_positives,
    approach_targets,
    delay_instructions,
    demo_negatives,
    hold_positives,
    instruction_images,
    save_instruction_figure,
)
from avid_rl.translation.networks import CycleGAN, PatchDiscriminator, ResnetGenerator
from avid_rl.translation.train import NonFiniteLossError, load_translator, train_cyclegan
from avid_rl.translation.transform import CycleGANTranslate
from avid_rl.translation.translators import (
    PAIRED_STATE,
    IdentityTranslator,
    OracleTranslator,
    apply_translator,
    build_translator,
    paired_state,
)

__all__ = [
    "CycleGAN",
    "CycleGANTranslate",
    "IdentityTranslator",
    "NonFiniteLossError",
    "PAIRED_STATE",
    "OracleTranslator",
    "PatchDiscriminator",
    "ResnetGenerator",
    "apply_translator",
    "approach_positives",
    "approach_targets",
    "build_translator",
    "delay_instructions",
    "fidelity_report",
    "demo_negatives",
    "hold_positives",
    "instruction_images",
    "l1_error",
    "load_translator",
    "paired_state",
    "psnr",
    "save_instruction_figure",
    "train_cyclegan",
]
