"""Speed and cost benchmarks: alternatives timed in alternating chunks in one process (`benchmarks.harness`)."""
