"""AVID's structured latent variable model, its ELBO, training, transforms and classifiers.

``WorldModel`` (encoder q(s|o), decoder p(o|s), Gaussian dynamics p(s'|s,a)),
``WorldModelLoss`` (the paper's ELBO as a TorchRL ``LossModule``), ``train_world_model`` /
``evaluate_world_model``, the ``LatentEncode`` / ``ClassifierReward`` transforms and the
per-stage ``StageClassifiers``. See docs/world_model.md.
"""

from avid_rl.world_model.classifiers import StageClassifiers, accuracy, precision_recall
from avid_rl.world_model.evaluate import evaluate_command, evaluate_world_model, write_evaluation
from avid_rl.world_model.loss import WorldModelLoss, gaussian_kl
from avid_rl.world_model.model import WorldModel, float_to_pixels, pixels_to_float
from avid_rl.world_model.train import (
    load_world_model,
    save_prediction_strips,
    save_reconstructions,
    save_world_model,
    train_world_model,
)
from avid_rl.world_model.transforms import ClassifierReward, LatentEncode

__all__ = [
    "ClassifierReward", "LatentEncode", "StageClassifiers", "WorldModel", "WorldModelLoss",
    "accuracy", "evaluate_command", "evaluate_world_model", "float_to_pixels", "gaussian_kl",
    "load_world_model", "pixels_to_float", "precision_recall",
    "save_prediction_strips", "save_reconstructions", "save_world_model", "train_world_model",
    "write_evaluation",
]
