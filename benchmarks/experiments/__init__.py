"""Experiment drivers: the App. D reproduction, its ablations, issue runs and their tables."""
