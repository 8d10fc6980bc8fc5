"""Reading TD3 algorithm checkpoints: where the RLModule lives, and the config they recorded
(`td3.checkpoint_config` makes it a TD3Config)."""

from __future__ import annotations

import os
import pickle

MODULE_SUBDIR = os.path.join("learner_group", "learner", "rl_module", "default_policy")
#: RLlib's Checkpointable file holding the algorithm's class and its config (as a dict).
CTOR_FILE = "class_and_ctor_args.pkl"


def module_path(checkpoint: str) -> str:
    """The RLModule folder inside an algorithm checkpoint (or the folder itself if it is one)."""
    candidate = os.path.join(checkpoint, MODULE_SUBDIR)
    if os.path.isdir(candidate):
        return candidate
    if os.path.isfile(os.path.join(checkpoint, "module_state.pkl")) or os.path.isfile(
        os.path.join(checkpoint, "module_state.pt")
    ):
        return checkpoint
    raise FileNotFoundError(
        f"no TD3 checkpoint at {checkpoint!r} (expected {MODULE_SUBDIR} inside): pass the folder "
        "written by algo.save_to_path(...) or by a Tune trial's checkpoint"
    )


def is_algorithm_checkpoint(path: str) -> bool:
    """Whether `path` is a whole algorithm checkpoint (algo.save_to_path, a Tune trial's
    checkpoint_*), which records its config; a bare RLModule folder is not."""
    return os.path.isfile(os.path.join(path, CTOR_FILE))


def read_ctor_config(checkpoint: str):
    """The config an algorithm checkpoint recorded (an AlgorithmConfig or its dict), None for a
    bare module folder (`td3.checkpoint_config` makes it a TD3Config)."""
    path = os.path.join(checkpoint, CTOR_FILE)
    if not os.path.isfile(path):
        return None
    with open(path, "rb") as f:
        ctor = pickle.load(f)
    (config,), _ = ctor["ctor_args_and_kwargs"]
    return config
