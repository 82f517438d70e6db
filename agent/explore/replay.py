"""Prioritized replay of the dynamics model's transitions: a numpy sum-tree per ensemble member and
predicted factor, as the original keeps one per member and output variable.

Each (member e, factor j) tree holds its own priorities and draws its own batch, which trains factor
j's network of member e (`DynamicsLearner.update` gives every channel its batch). So a transition that
is rare for one factor (the meatball's status changing, a thaw) is replayed for that factor's network,
not drowned by the other factors' errors as one summed loss per member was (science audit §1 row 8:
kitchen priorities 0.61/0.82/1.00 at the 10/50/90 % quantiles, i.e. near-uniform sampling).

Sampling is proportional to the stored priority p = clip((loss / scale)^alpha, min_priority,
1 / min_priority): loss is the factor's own per-sample negative log-likelihood [nats] (from the
update's own forward or a second one, `TrainConfig.per_priority`; raw, not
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


class SumTrees:
    """K sum-trees over the same `capacity` slots in one (K, 2 size) array, so updating or sampling
    all of them costs one numpy operation per tree level (the replay keeps E x N of them).
    """

    def __init__(self, n_trees: int, capacity: int):
        if capacity < 1 or n_trees < 1:
            raise AgentConfigError(f"SumTrees needs n_trees and capacity >= 1, got {n_trees}, {capacity}")
        self.k, self.capacity = int(n_trees), int(capacity)
        self.size = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.size.bit_length() - 1
        self.tree = np.zeros((self.k, 2 * self.size), np.float64)
        self._rows = np.arange(self.k)[:, None]

    @property
    def totals(self) -> np.ndarray:
        return self.tree[:, 1]

    def leaves(self, n: int) -> np.ndarray:
        """(K, n) the first n slots' priorities (a view)."""
        return self.tree[:, self.size : self.size + n]

    def update(self, index: np.ndarray, priority: np.ndarray) -> None:
        """Tree k's slots index[k] (K, B) get priority[k] (K, B) (broadcast); ancestors refreshed."""
        idx = np.asarray(index, np.int64)
        idx = np.broadcast_to(idx, (self.k, idx.shape[-1])) if idx.ndim == 1 else idx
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
        self.tree[self._rows, node] = p
        for _ in range(self.depth):
            node = node >> 1
            self.tree[self._rows, node] = (
                self.tree[self._rows, 2 * node] + self.tree[self._rows, 2 * node + 1]
            )

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(K, n) slots, row k drawn from tree k proportionally to priority (stratified)."""
        total = self.totals
        if (total <= 0).any():
            raise AgentConfigError("cannot sample from a sum-tree whose priorities are all 0")
        u = (np.arange(n) + rng.random((self.k, n))) * (total[:, None] / n)
        u = np.minimum(u, np.nextafter(total, 0)[:, None])
        mass = u.copy()
        node = np.ones(u.shape, np.int64)
        for _ in range(self.depth):
            left = 2 * node
            lv = self.tree[self._rows, left]
            right = mass >= lv
            mass = np.where(right, mass - lv, mass)
            node = np.where(right, left + 1, left)
        out = np.minimum(node - self.size, self.capacity - 1)
        bad = self.tree[self._rows, out + self.size] <= 0  # round-off onto an empty slot: redraw exactly
        for k in np.flatnonzero(bad.any(1)):
            cum = np.cumsum(self.tree[k, self.size : self.size + self.capacity])
            out[k, bad[k]] = np.searchsorted(cum, u[k, bad[k]], side="right").clip(0, self.capacity - 1)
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
        self.trees = SumTrees(n_members * n_factors, capacity)  # tree (e, j) is row e * n_factors + j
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
        self.trees.update(idx, self.max_priority.reshape(-1, 1))
        self.added += n
        self.full = self.full or self.pos + n >= self.capacity
        self.pos = int((self.pos + n) % self.capacity)

    def sample(self, batch_size: int) -> np.ndarray:
        """Indices (E, F, batch_size): the batch of member e's factor-j network from tree (e, j)."""
        if len(self) == 0:
            raise AgentConfigError("the replay buffer is empty")
        return self.trees.sample(batch_size, self.rng).reshape(self.n_members, self.n_factors, batch_size)

    def probabilities(self, member: int = 0, factor: int = 0) -> np.ndarray:
        """(len,) the probability that one draw of tree (member, factor) picks each stored transition."""
        leaves = self.leaves(member, factor)
        return leaves / leaves.sum()

    def leaves(self, member: int = 0, factor: int = 0) -> np.ndarray:
        """(len,) the stored priorities of tree (member, factor)."""
        return self.trees.leaves(len(self))[member * self.n_factors + factor].copy()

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
        k, b = self.n_members * self.n_factors, index.shape[-1]
        self.trees.update(index.reshape(k, b), p.reshape(k, b))
        self.max_priority = np.maximum(self.max_priority, p.max(-1))

    def state_dict(self) -> dict[str, Any]:
        n = len(self)
        leaves = self.trees.leaves(n).reshape(self.n_members, self.n_factors, n).copy()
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
        self.trees.tree[:] = 0.0
        k = self.n_members * self.n_factors
        self.trees.update(np.broadcast_to(np.arange(n), (k, n)), leaves.reshape(k, n))
        self.max_priority = np.asarray(state["max_priority"], np.float64).copy()
        self.scale = np.asarray(state["scale"], np.float64).copy()
        self.rng.bit_generator.state = state["rng"]
        self.pos, self.full, self.added = int(state["pos"]), bool(state["full"]), int(state["added"])
