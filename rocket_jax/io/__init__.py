"""Input and output: parameter files, result files, plots and figures, the paper's report."""
