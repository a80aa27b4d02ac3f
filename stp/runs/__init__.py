"""A trained run on disk: its config, checkpoint format, folder layout and loading for
inference. Training writes runs; planning, evaluation and the benchmarks only read them,
so they import this package, never `stp.training`."""
