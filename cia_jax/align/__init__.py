"""IAAformer, alignment losses, hindsight augmentation, metrics and training (Contrast).

Modules: `losses` (TCC / HIC / monotonic / total, Eq. 3.6-total-loss), `model` (IAAformer,
`embed(params, priors, config)`), `augment` (hindsight augmentation, Sec. 3.2.2), `metrics`
(Kendall's tau, phase classification and progression, Sec. 4.1.3), `train` (jitted
`train_step`, epochs in `lax.scan`, orbax checkpoints), `peers` (TCC, LAV, CASA and the
Table IV ablations as trainer methods), `selection` (alignment distance = the reward, and
video selection, Sec. 4.1.2).
"""
