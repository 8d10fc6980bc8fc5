"""A flat ring buffer of transitions for TD3.

RLlib's `EpisodeReplayBuffer` samples episode objects and rebuilds a batch through the
learner connector, which costs more than the TD3 update it feeds. This buffer keeps
preallocated numpy columns and samples a ready batch by fancy indexing
(benchmarks/speed/td3_throughput.py measures the whole loop).
It stores the module's actions (for latent agents: the latent action), as TD3 needs.

The columns are views into one array of rows (s, a, r, s', terminated): a sample gathers
each transition's row once, a few adjacent cache lines, instead of one scattered read per
column (the rows are random: a full buffer of 10^6 transitions is far larger than the cache).
"""

from __future__ import annotations

from typing import Dict, Iterable

import numpy as np

from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_episode import SingleAgentEpisode

COLUMNS = (Columns.OBS, Columns.ACTIONS, Columns.REWARDS, Columns.NEXT_OBS, Columns.TERMINATEDS)


class TransitionReplayBuffer:
    """Uniform replay over the last `capacity` transitions (s, a, r, s', terminated).

    Truncated transitions are stored with terminated = 0, so TD3 bootstraps through a
    time limit, and only a true termination cuts the return.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        widths = {Columns.OBS: self.obs_dim, Columns.ACTIONS: self.act_dim, Columns.REWARDS: 0,
                  Columns.NEXT_OBS: self.obs_dim, Columns.TERMINATEDS: 0}  # 0: a scalar column
        self._rows = np.zeros((self.capacity, sum(max(w, 1) for w in widths.values())), np.float32)
        #: Where each column lies in a row: {key: slice (a vector column) or int (a scalar)}.
        self._where: Dict[str, object] = {}
        start = 0
        for key in COLUMNS:
            width = widths[key]
            self._where[key] = slice(start, start + width) if width else start
            start += max(width, 1)
        #: Each column as a (capacity, ...) view of the rows.
        self._data = {key: self._rows[:, where] for key, where in self._where.items()}
        self._next = 0  # where the next transition goes
        self._size = 0
        self.num_added_lifetime = 0

    def __len__(self) -> int:
        return self._size

    def add(self, columns: Dict[str, np.ndarray]) -> None:
        """Append n transitions given as columns (each with leading dim n)."""
        n = len(columns[Columns.REWARDS])
        if n == 0:
            return
        self.num_added_lifetime += n  # all of them, also those an oversized add drops at once
        if n > self.capacity:  # only the newest `capacity` survive anyway
            columns = {k: v[-self.capacity :] for k, v in columns.items()}
            n = self.capacity
        end = self._next + n
        if end <= self.capacity:  # one run of rows (the usual case): slices, no index array
            rows = slice(self._next, end)
        else:
            rows = (self._next + np.arange(n)) % self.capacity
        for key in COLUMNS:
            self._rows[rows, self._where[key]] = np.asarray(columns[key]).reshape(
                (n, -1) if isinstance(self._where[key], slice) else (n,))
        self._next = (self._next + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def add_episodes(self, episodes: Iterable[SingleAgentEpisode]) -> int:
        """Append every transition of the given episode chunks; returns how many."""
        added = 0
        for ep in episodes:
            T = len(ep)
            if T == 0:
                continue
            obs = np.asarray(ep.get_observations(), np.float32).reshape(T + 1, self.obs_dim)
            terminateds = np.zeros(T, np.float32)
            if ep.is_terminated:
                terminateds[-1] = 1.0
            self.add(
                {
                    Columns.OBS: obs[:-1],
                    Columns.ACTIONS: np.asarray(ep.get_actions(), np.float32),
                    Columns.REWARDS: np.asarray(ep.get_rewards(), np.float32),
                    Columns.NEXT_OBS: obs[1:],
                    Columns.TERMINATEDS: terminateds,
                }
            )
            added += T
        return added

    def sample(self, num_items: int, rng: np.random.Generator) -> Dict[str, np.ndarray]:
        """`num_items` transitions drawn uniformly with replacement."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self._size, size=num_items)
        rows = self._rows[idx]  # one gather; then each column as its own contiguous array
        return {key: np.ascontiguousarray(rows[:, where]) for key, where in self._where.items()}

    def get_state(self) -> Dict:
        # The physical layout is kept as it is, so the same sampled indices hit the same
        # transitions after a restore (a restored algorithm's next update is identical).
        n = self._size
        return {
            "capacity": self.capacity,
            "next": self._next,
            "size": n,
            "num_added_lifetime": self.num_added_lifetime,
            "data": {key: self._data[key][:n].copy() for key in COLUMNS},
        }

    def set_state(self, state: Dict) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"replay buffer checkpoint has capacity {state['capacity']}, this buffer "
                f"{self.capacity}: restore with the same replay_buffer_config['capacity']"
            )
        n = int(state["size"])
        for key in COLUMNS:
            self._data[key][:n] = state["data"][key]
        self._size = n
        self._next = int(state["next"])
        self.num_added_lifetime = int(state["num_added_lifetime"])
