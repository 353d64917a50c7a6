"""The ``logger=`` group: one TorchRL ``Logger`` per training component, built from config.

``make_logger(cfg.logger, "world_model", out_dir)`` gives a CSV, TensorBoard, Weights &
Biases (offline by default) or MLflow logger writing under ``out_dir``. Every training
loop logs ``<component>/<scalar>`` names through it (``world_model/elbo``,
``cyclegan/loss_G``, ``classifiers/loss_stage1``, ``algorithm/highest_prob``, ``bc/loss``,
...), so a sweep's runs line up in any of them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

DEFAULT_LOGGER = "csv"  # conf/logger/csv.yaml: what a config without a logger group gets


def check_logger(logger_cfg: DictConfig | dict[str, Any]) -> None:
    """Fail now, not after an hour of training, when the logger's package is missing."""
    import importlib.util

    node = OmegaConf.create(logger_cfg)
    for key in ("name", "dir_arg", "build"):
        if key not in node:
            raise ValueError(f"logger config needs {key!r} (see conf/logger/*.yaml), got "
                             f"{sorted(node)}")
    module = node.get("requires")
    if module and importlib.util.find_spec(str(module)) is None:
        raise ValueError(f"logger={node.name} needs the {module!r} package, which is not "
                         f"installed (pip install {module}; or logger=csv)")


def make_logger(logger_cfg: DictConfig | dict[str, Any] | None, component: str,
                log_dir: str | os.PathLike) -> Any:
    """A TorchRL logger named ``component`` writing under ``log_dir`` (``None``: CSV)."""
    if logger_cfg is None:
        from avid_rl import config_dir

        logger_cfg = OmegaConf.load(Path(config_dir()) / "logger" / f"{DEFAULT_LOGGER}.yaml")
    node = OmegaConf.create(logger_cfg)
    check_logger(node)
    folder = Path(log_dir)
    folder.mkdir(parents=True, exist_ok=True)
    where: str = str(folder)
    if node.dir_arg == "tracking_uri":  # MLflow: a server, or a file store in the folder
        where = node.get("tracking_uri") or (folder / component / "mlruns").resolve().as_uri()
    elif node.dir_arg == "save_dir":  # wandb: its files in the component's own folder
        where = str(folder / component)
        Path(where).mkdir(parents=True, exist_ok=True)
    try:
        return instantiate(node.build)(exp_name=component, **{str(node.dir_arg): where})
    except ImportError as err:  # the logger's optional package
        raise RuntimeError(f"logger={node.name} could not be built ({err}); install its "
                           f"package or pick another logger (conf/logger/)") from err


__all__ = ["check_logger", "make_logger"]
