"""Monte Carlo ensembles: the compiled block runner, the block-order merge of statistics,
the result type, numerical-fault flags and checkpoints."""
