"""Human and robot priors: file format, kinematic chain, smoothing, synthetic demonstrations."""
