"""Resumable, kill-safe Tune experiments in a folder, with no SALAS in them.

- `experiment`: `fit_experiment`, the one function that starts or restores a Tune experiment;
- `trial_folders`: Tune's trial folders read back without Ray (curves, checkpoints, errors);
- `relocation`: the paths a moved experiment folder names, re-rooted;
- `state_repair`: Tune's experiment state file mended after a kill cut its copy short;
- `kill_safe`: a trial restored past a checkpoint Tune deleted just before a kill;
- `checkpoint_manifest`: whether a checkpoint on storage is whole (the manifest its trial wrote);
- `storage`: a full disk recognised, reported in one line, and resumed from.
"""
