"""Learning-parity benchmarks: alternatives trained side by side at equal budgets and seeds."""
