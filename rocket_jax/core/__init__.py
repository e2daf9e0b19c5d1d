"""Bottom layer: errors and range checks, progress meters, atomic file writes."""
