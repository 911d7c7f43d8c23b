"""IAAformer, alignment losses, hindsight augmentation, metrics and training (Contrast)."""
