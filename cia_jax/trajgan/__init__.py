"""TrajGAN, GAN inversion and semantic directions (Imitate)."""
