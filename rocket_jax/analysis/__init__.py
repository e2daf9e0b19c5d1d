"""Analysis: statistical tests and the paper's computation."""
