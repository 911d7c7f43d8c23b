"""Hardware adapters (simulated robot, Realman RM65) and shared trajectory safety checks."""
