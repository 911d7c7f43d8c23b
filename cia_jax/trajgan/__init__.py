"""TrajGAN, GAN inversion and semantic directions (Imitate, Sec. 3.4).

Public API (stable, used by the adapt stage):
  - `TrajGANConfig`, `TrajGANParams`, `init_state`, `train`, `generate`, `save_params`,
    `load_params` (`train.py`, `model.py`);
  - `contact_point` (`contact.py`), `resample_traj` (`data.py`);
  - `invert`, `InversionResult`, `success_confidence`, `accepted` (`inversion.py`);
  - `semantic_directions`, `fc_matrix`, `edit` (`directions.py`).
"""

from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.data import resample_traj, trajectories_from_priors
from cia_jax.trajgan.directions import edit, fc_matrix, semantic_directions
from cia_jax.trajgan.inversion import InversionResult, accepted, invert, success_confidence
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import (
    TrajGANParams,
    generate,
    init_state,
    load_params,
    save_params,
    train,
)

__all__ = [
    "InversionResult",
    "TrajGANConfig",
    "TrajGANParams",
    "accepted",
    "contact_point",
    "edit",
    "fc_matrix",
    "generate",
    "init_state",
    "invert",
    "load_params",
    "resample_traj",
    "save_params",
    "semantic_directions",
    "success_confidence",
    "train",
    "trajectories_from_priors",
]
