"""Prioritized replay of the dynamics model's transitions: a numpy sum-tree per ensemble member and
predicted factor, as the original keeps one per member and output variable.

Each (member e, factor j) tree holds its own priorities and draws its own batch, which trains factor
j's network of member e (`DynamicsLearner.update` gives every channel its batch). So a transition that
is rare for one factor (the meatball's status changing, a thaw) is replayed for that factor's network,
not drowned by the other factors' errors as one summed loss per member was (science audit §1 row 8:
kitchen priorities 0.61/0.82/1.00 at the 10/50/90 % quantiles, i.e. near-uniform sampling).

Sampling is proportional to the stored priority p = clip((loss / scale)^alpha, min_priority,
1 / min_priority): loss is the factor's own per-sample negative log-likelihood [nats] (raw, not
squashed by 1 - e^-x, which saturated), scale the running mean of that tree's batch losses, so a
priority says "this many times harder than typical" while the model's loss falls; alpha is the
seed's "level of prioritization" (0.5; 0 is uniform). New transitions enter at the tree's largest
stored priority, so each is drawn soon after it arrives. As in the original there is no
importance-sampling correction.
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
    """A ring buffer of transitions (flat obs, action, flat next obs) with one sum-tree per (member, factor).

    capacity: transitions kept (oldest overwritten) [transitions]
    n_members, n_factors: the trees, n_members x n_factors (n_factors 1: one tree per member)
    alpha: prioritization exponent (0: uniform)
    min_priority: floor of a stored priority (so no transition starves); the cap is its inverse
    scale_decay: per update, of the running mean loss that priorities are relative to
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
        n_factors: int = 1,
        scale_decay: float = 0.99,
    ):
        if capacity < 1 or n_members < 1 or n_factors < 1:
            raise AgentConfigError(
                f"capacity, n_members and n_factors must be >= 1, got {capacity}, {n_members}, {n_factors}"
            )
        if not 0.0 <= alpha <= 1.0:
            raise AgentConfigError(f"PER alpha must lie in [0, 1], got {alpha}")
        if not 0.0 < min_priority <= 1.0:
            raise AgentConfigError(f"min_priority must lie in (0, 1], got {min_priority}")
        if not 0.0 <= scale_decay < 1.0:
            raise AgentConfigError(f"scale_decay must lie in [0, 1), got {scale_decay}")
        self.capacity, self.alpha, self.min_priority = int(capacity), float(alpha), float(min_priority)
        self.n_members, self.n_factors, self.scale_decay = int(n_members), int(n_factors), float(scale_decay)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, *action_shape), action_dtype)
        self.trees = [[SumTree(capacity) for _ in range(n_factors)] for _ in range(n_members)]
        self.max_priority = np.ones((n_members, n_factors), np.float64)
        self.scale = np.full((n_members, n_factors), np.nan)
        self.rng = np.random.default_rng(seed)
        self.pos = 0
        self.full = False
        self.added = 0

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Append a batch of transitions at the current maximum priority of each tree."""
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.action[idx], self.next_obs[idx] = obs, action, next_obs
        for e in range(self.n_members):
            for j in range(self.n_factors):
                self.trees[e][j].update(idx, self.max_priority[e, j])
        self.added += n
        self.full = self.full or self.pos + n >= self.capacity
        self.pos = int((self.pos + n) % self.capacity)

    def sample(self, batch_size: int) -> np.ndarray:
        """Indices (E, F, batch_size): the batch of member e's factor-j network from tree (e, j)."""
        if len(self) == 0:
            raise AgentConfigError("the replay buffer is empty")
        return np.stack([np.stack([t.sample(batch_size, self.rng) for t in row]) for row in self.trees])

    def probabilities(self, member: int = 0, factor: int = 0) -> np.ndarray:
        """(len,) the probability that one draw of tree (member, factor) picks each stored transition."""
        t = self.trees[member][factor]
        leaves = t.tree[t.size : t.size + len(self)]
        return leaves / leaves.sum()

    def priority(self, loss: np.ndarray, scale: Any = 1.0) -> np.ndarray:
        """Stored priority for per-sample losses [nats] relative to `scale` (broadcast)."""
        rel = np.maximum(np.asarray(loss, np.float64), 0.0) / np.maximum(np.asarray(scale, np.float64), 1e-12)
        return np.clip(rel**self.alpha, self.min_priority, 1.0 / self.min_priority)

    def update(self, index: np.ndarray, loss: np.ndarray) -> None:
        """New priorities from per-sample losses; index and loss shaped (E, F, B): tree (e, j)'s
        batch and factor j's loss under member e on it."""
        loss = np.asarray(loss, np.float64)
        if index.shape != loss.shape or index.shape[:2] != (self.n_members, self.n_factors):
            raise AgentConfigError(
                f"index and loss must be shaped (members {self.n_members}, factors {self.n_factors}, batch), "
                f"got {index.shape} and {loss.shape}"
            )
        batch_mean = np.maximum(loss, 0.0).mean(-1)
        d = self.scale_decay
        self.scale = np.where(np.isnan(self.scale), batch_mean, d * self.scale + (1 - d) * batch_mean)
        p = self.priority(loss, self.scale[..., None])
        for e in range(self.n_members):
            for j in range(self.n_factors):
                self.trees[e][j].update(index[e, j], p[e, j])
        self.max_priority = np.maximum(self.max_priority, p.max(-1))

    def state_dict(self) -> dict[str, Any]:
        n = len(self)
        leaves = np.stack([np.stack([t.tree[t.size : t.size + n] for t in row]) for row in self.trees])
        return {
            "obs": self.obs[:n].copy(), "action": self.action[:n].copy(), "next_obs": self.next_obs[:n].copy(),
            "leaves": leaves, "max_priority": self.max_priority.copy(), "scale": self.scale.copy(),
            "rng": self.rng.bit_generator.state, "pos": self.pos, "full": self.full, "added": self.added,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = len(state["obs"])
        if n > self.capacity:
            raise AgentConfigError(f"saved replay holds {n} transitions, more than capacity {self.capacity}")
        leaves = np.asarray(state["leaves"])
        if leaves.shape[:2] != (self.n_members, self.n_factors):
            raise AgentConfigError(
                f"saved replay has {leaves.shape[0]} x {leaves.shape[1]} trees, this one "
                f"{self.n_members} x {self.n_factors} (members x factors)"
            )
        self.obs[:n], self.action[:n], self.next_obs[:n] = state["obs"], state["action"], state["next_obs"]
        for row, row_leaves in zip(self.trees, leaves):
            for tree, lv in zip(row, row_leaves):
                tree.tree[:] = 0.0
                tree.update(np.arange(n), lv)
        self.max_priority = np.asarray(state["max_priority"], np.float64).copy()
        self.scale = np.asarray(state["scale"], np.float64).copy()
        self.rng.bit_generator.state = state["rng"]
        self.pos, self.full, self.added = int(state["pos"]), bool(state["full"]), int(state["added"])
