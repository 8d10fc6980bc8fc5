"""Reading TD3 algorithm checkpoints: where the RLModule lives, and the config they were made with."""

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


def checkpoint_config(checkpoint: str):
    """The TD3Config an algorithm checkpoint was trained with, or None for a bare module folder."""
    from salas_ray.td3.td3 import TD3Config

    path = os.path.join(checkpoint, CTOR_FILE)
    if not os.path.isfile(path):
        return None
    with open(path, "rb") as f:
        ctor = pickle.load(f)
    (config,), _ = ctor["ctor_args_and_kwargs"]
    return config if isinstance(config, TD3Config) else TD3Config().update_from_dict(config)
