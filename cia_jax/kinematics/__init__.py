"""Rotations, RM65 forward kinematics and Jacobian, the one damped-least-squares IK and the
closed-form IK branches.

The ground floor of cia-jax: imports nothing of the project outside this package, so the
priors, the simulator, the hardware adapters and the planner all build on it.
"""
