"""The test suite, a package: shared helpers are imported as `tests.helpers` (and `tests.synthetic`,
`tests.replay_batches`); tests/conftest.py holds the fixtures."""
