"""Re-rooting the paths of a moved experiment folder (salas_ray.folder_moves)."""

import os
from types import SimpleNamespace

from salas_ray.folder_moves import FolderMoves, moved_roots, relocate_path, relocate_tree


def test_the_moved_roots_drop_the_common_trailing_folders():
    assert moved_roots("/a/b/exp/search", "/c/exp/search") == ("/a/b", "/c")
    assert moved_roots("/a/exp/search", "/b/exp2/search") == ("/a/exp", "/b/exp2")  # renamed
    assert moved_roots("/a/x", "/b/y") == ("/a/x", "/b/y")
    old, new = moved_roots("/same/place", "/same/place")
    assert old == new  # nothing to re-root


def test_a_path_moves_only_from_inside_the_old_root_and_only_where_it_now_exists(tmp_path):
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "spaces.npz").write_bytes(b"")
    old, new = str(tmp_path / "old"), str(tmp_path / "new")
    assert relocate_path(os.path.join(old, "spaces.npz"), old, new) == os.path.join(new, "spaces.npz")
    assert relocate_path(os.path.join(old, "gone.npz"), old, new) == os.path.join(old, "gone.npz")
    assert relocate_path(os.path.join(old, "gone.npz"), old, new, must_exist=False) == os.path.join(new, "gone.npz")
    assert relocate_path("/elsewhere/spaces.npz", old, new) == "/elsewhere/spaces.npz"
    assert relocate_path(old + "2/spaces.npz", old, new) == old + "2/spaces.npz"  # a sibling, not inside
    assert relocate_path("relative.npz", old, new) == "relative.npz"


def test_a_config_tree_is_rewritten_where_it_names_moved_files(tmp_path):
    (tmp_path / "new" / "native").mkdir(parents=True)
    for name in ("latent_spaces.npz", "native/checkpoint_000001"):
        (tmp_path / "new" / name).write_bytes(b"")
    old, new = str(tmp_path / "old"), str(tmp_path / "new")
    config = {"seed": 3, "lr": 1e-3, "action_map": {"class": "x.Y", "path": f"{old}/latent_spaces.npz", "dim": 2},
              "restore_from": f"{old}/native/checkpoint_000001", "hiddens": [256, 256], "note": None}
    moved, changed = relocate_tree(config, [(old, new)])
    assert changed
    assert moved["action_map"] == {"class": "x.Y", "path": f"{new}/latent_spaces.npz", "dim": 2}
    assert moved["restore_from"] == f"{new}/native/checkpoint_000001"
    assert {k: moved[k] for k in ("seed", "lr", "hiddens", "note")} == {"seed": 3, "lr": 1e-3, "hiddens": [256, 256],
                                                                         "note": None}
    assert config["action_map"]["path"] == f"{old}/latent_spaces.npz"  # the original is not mutated
    same, changed = relocate_tree({"a": [1, "x"]}, [(old, new)])
    assert not changed


class _Trial(SimpleNamespace):
    PENDING, PAUSED, RUNNING, TERMINATED = "PENDING", "PAUSED", "RUNNING", "TERMINATED"

    def set_config(self, config):
        self.config = config


def test_the_callback_rewrites_unfinished_trials_after_a_move_and_remembers_every_place(tmp_path):
    a, b, c = (str(tmp_path / p / "exp" / "search") for p in "abc")
    os.makedirs(c)
    with open(os.path.join(os.path.dirname(c), "latent_spaces.npz"), "w"):
        pass
    spaces_a = os.path.join(os.path.dirname(a), "latent_spaces.npz")
    moves = FolderMoves(a)

    def trials(where, *statuses):
        return [_Trial(storage=SimpleNamespace(experiment_fs_path=where), status=s,
                       config={"action_map": {"path": spaces_a}}) for s in statuses]

    here = trials(a, "PENDING")
    moves.on_step_begin(0, here)  # not moved: nothing changes
    assert here[0].config["action_map"]["path"] == spaces_a
    moves.on_step_begin(0, trials(b, "TERMINATED"))  # moved to b (nothing to rewrite there: b has no files)
    restored = FolderMoves(a)
    restored.set_state(moves.get_state())  # Tune restores the callback's state
    assert restored.places == [a, b]
    at_c = trials(c, "PENDING", "PAUSED", "TERMINATED")
    restored.on_step_begin(0, at_c)  # configs still name a (Tune's unresolved copy): mapped to c too
    new_spaces = os.path.join(os.path.dirname(c), "latent_spaces.npz")
    assert [t.config["action_map"]["path"] for t in at_c] == [new_spaces, new_spaces, spaces_a]
    assert restored.places == [a, b, c]
