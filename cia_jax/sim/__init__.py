"""RM65 + Inspire-style hand in MJX / MuJoCo: scenes, Cartesian control, rollouts."""
