"""Prioritized replay of the dynamics model's transitions: a numpy sum-tree per ensemble member.

Sampling is proportional to the stored priority, which is the raw priority to the power alpha
(the seed's PER "level of prioritization", 0.5; alpha 0 is uniform sampling). New transitions
enter at the largest stored priority, so each is drawn soon after it arrives. After a member
trains on a batch, its priorities become p = clip((1 - exp(-loss))^alpha, min_priority, 1), with
loss that member's per-sample negative log-likelihood summed over factors: the original's
1 - e^{-CE} for categorical outputs, the same squashing for continuous ones so one bounded scale
serves both. As in the original there is no importance-sampling correction.

Each ensemble member samples its own batch from its own tree (the members' losses differ), which
is how the original's per-channel trees keep ensemble members decorrelated.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import AgentConfigError


class SumTree:
    """Priorities of `capacity` slots in a binary sum-tree: O(log n) update and sampling, vectorized.

    Leaves live at `tree[size + i]`; every inner node holds the sum of its two children, so the
    root `tree[1]` is the total.
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise AgentConfigError(f"SumTree capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.size = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.size.bit_length() - 1
        self.tree = np.zeros(2 * self.size, np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, index: Any) -> np.ndarray:
        return self.tree[self.size + np.asarray(index, np.int64)]

    def update(self, index: Any, priority: Any) -> None:
        """Set the priorities of slots `index` (later duplicates win) and refresh their ancestors."""
        idx = np.atleast_1d(np.asarray(index, np.int64))
        p = np.broadcast_to(np.asarray(priority, np.float64), idx.shape)
        if idx.size == 0:
            return
        if idx.min() < 0 or idx.max() >= self.capacity:
            raise AgentConfigError(
                f"slot indices must lie in [0, {self.capacity}), got {idx.min()}..{idx.max()}"
            )
        if not np.isfinite(p).all() or (p < 0).any():
            raise AgentConfigError("priorities must be finite and >= 0")
        node = idx + self.size
        self.tree[node] = p
        for _ in range(self.depth):
            node = np.unique(node >> 1)
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """The slot whose cumulative-priority interval holds each value of `mass` in [0, total)."""
        u = np.asarray(mass, np.float64).copy()
        node = np.ones(u.shape, np.int64)
        for _ in range(self.depth):
            left = 2 * node
            lv = self.tree[left]
            right = u >= lv
            u = np.where(right, u - lv, u)
            node = np.where(right, left + 1, left)
        # Float round-off can step onto an empty leaf at the far right; clamp into the filled range.
        return np.minimum(node - self.size, self.capacity - 1)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n slots drawn proportionally to priority (stratified: one draw per 1/n of the mass)."""
        total = self.total
        if total <= 0:
            raise AgentConfigError("cannot sample from a sum-tree whose priorities are all 0")
        u = (np.arange(n) + rng.random(n)) * (total / n)
        out = self.find(np.minimum(u, np.nextafter(total, 0)))
        # A zero-priority slot can only be hit through round-off; redraw those by the exact cumsum.
        bad = self.get(out) <= 0
        if bad.any():
            leaves = self.tree[self.size : self.size + self.capacity]
            out[bad] = np.searchsorted(np.cumsum(leaves), u[bad], side="right").clip(0, self.capacity - 1)
        return out


class PrioritizedReplay:
    """A ring buffer of transitions (flat obs, action, flat next obs) with one sum-tree per member.

    capacity: transitions kept (oldest overwritten) [transitions]
    alpha: prioritization exponent (0: uniform)
    min_priority: floor of a stored priority, so no transition starves
    """

    def __init__(
        self,
        obs_dim: int,
        action_shape: tuple[int, ...],
        action_dtype: Any,
        capacity: int,
        n_members: int,
        alpha: float = 0.5,
        min_priority: float = 0.05,
        seed: int = 0,
    ):
        if capacity < 1 or n_members < 1:
            raise AgentConfigError(f"capacity and n_members must be >= 1, got {capacity}, {n_members}")
        if not 0.0 <= alpha <= 1.0:
            raise AgentConfigError(f"PER alpha must lie in [0, 1], got {alpha}")
        if not 0.0 < min_priority <= 1.0:
            raise AgentConfigError(f"min_priority must lie in (0, 1], got {min_priority}")
        self.capacity, self.alpha, self.min_priority = int(capacity), float(alpha), float(min_priority)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, *action_shape), action_dtype)
        self.trees = [SumTree(capacity) for _ in range(n_members)]
        self.max_priority = np.ones(n_members, np.float64)
        self.rng = np.random.default_rng(seed)
        self.pos = 0
        self.full = False
        self.added = 0

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Append a batch of transitions at the current maximum priority of each member."""
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.action[idx], self.next_obs[idx] = obs, action, next_obs
        for tree, p in zip(self.trees, self.max_priority):
            tree.update(idx, p)
        self.added += n
        self.full = self.full or self.pos + n >= self.capacity
        self.pos = int((self.pos + n) % self.capacity)

    def sample(self, batch_size: int) -> np.ndarray:
        """Indices (E, batch_size): member e's batch from member e's tree."""
        if len(self) == 0:
            raise AgentConfigError("the replay buffer is empty")
        return np.stack([t.sample(batch_size, self.rng) for t in self.trees])

    def priority(self, loss: np.ndarray) -> np.ndarray:
        """Stored priority for per-sample losses (any shape) [nats]."""
        raw = -np.expm1(-np.maximum(np.asarray(loss, np.float64), 0.0))
        return np.clip(raw**self.alpha, self.min_priority, 1.0)

    def update(self, index: np.ndarray, loss: np.ndarray) -> None:
        """New priorities from each member's per-sample loss; index and loss shaped (E, B)."""
        p = self.priority(loss)
        for e, tree in enumerate(self.trees):
            tree.update(index[e], p[e])
            self.max_priority[e] = max(self.max_priority[e], float(p[e].max()))

    def state_dict(self) -> dict[str, Any]:
        n = len(self)
        return {
            "obs": self.obs[:n].copy(), "action": self.action[:n].copy(), "next_obs": self.next_obs[:n].copy(),
            "leaves": np.stack([t.tree[t.size : t.size + n] for t in self.trees]),
            "max_priority": self.max_priority.copy(), "rng": self.rng.bit_generator.state,
            "pos": self.pos, "full": self.full, "added": self.added,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = len(state["obs"])
        if n > self.capacity:
            raise AgentConfigError(f"saved replay holds {n} transitions, more than capacity {self.capacity}")
        self.obs[:n], self.action[:n], self.next_obs[:n] = state["obs"], state["action"], state["next_obs"]
        for tree, leaves in zip(self.trees, state["leaves"]):
            tree.tree[:] = 0.0
            tree.update(np.arange(n), leaves)
        self.max_priority = np.asarray(state["max_priority"], np.float64).copy()
        self.rng.bit_generator.state = state["rng"]
        self.pos, self.full, self.added = int(state["pos"]), bool(state["full"]), int(state["added"])
