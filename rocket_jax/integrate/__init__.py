"""Time integration: the time grid, fixed-step RK4 and single flights."""
