"""GLiDE+Planning: mode-aware motion from the learned classifier alone.

In the first mode (free space, not convex) the agent follows an RRT toward the first
pseudo-attractor through states the classifier assigns to modes that may be entered from
the first one, keeping ``clearance`` from the others (less near the root, which lies on
the boundary with mode 1): the classifier's boundaries are off by a few tenths where no
label pins them. The tree is grown once per training seed from the attractor outward
over the whole state space, so every start, and every state a perturbation throws the
agent to, is joined to it by one checked segment and then follows parent links to the
root; a state inside a forbidden mode first leaves it the shortest way. In a later mode
k, a potential field pulls toward the attractor of mode k while every step must land in
a state predicted as mode k or a feasible next mode (otherwise the step turns until it
does).

The current mode is the classifier's prediction filtered by the plan
(:func:`~modeground.policies.monitor.track_modes`). When it changes unexpectedly (the
agent was thrown back to free space, or moved where its last action could not take it)
the agent replans: it joins the tree again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modeground.policies.clearance import ClearanceMaps
from modeground.policies.guard import forward_steps, guard_steps
from modeground.policies.mode_bc import pseudo_attractors, unit_toward
from modeground.policies.monitor import track_modes
from modeground.policies.space import StepSpace


@dataclass(frozen=True)
class PlannerConfig:
    nodes: int = 2000  # RRT size
    step: float = 0.5  # RRT extension length
    check: float = 0.05  # spacing of the checked points along an edge
    clearance: float = 0.9  # distance kept from modes that may not be entered, away from the root
    clearance_slope: float = 0.5  # near the root (the entry into mode 1) the kept distance shrinks
    resolution: float = 0.05  # grid of the clearance map
    candidates: int = 16  # tree nodes tried when joining a state to the tree
    turn_degrees: float = 20.0  # potential-field step turned in these increments when blocked


class FreeSpaceRegion:
    """Where the tree may go: clearance from forbidden modes of at least ``clearance``,
    shrinking toward the root as ``root clearance + slope * distance to the root``, so the
    tree can reach an entry point that lies close to a forbidden mode."""

    def __init__(self, clearance: ClearanceMaps, root: np.ndarray, config: PlannerConfig):
        self.maps, self.root, self.config = clearance, root, config
        self.root_clearance = float(self.map(root[None])[0])

    def map(self, points: np.ndarray) -> np.ndarray:
        """Clearance in free space (mode 0) at ``points: (..., 2)``."""
        return self.maps(np.zeros((), dtype=np.int64), points)

    def required(self, points: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
        """The clearance demanded at ``points: (..., 2)``; ``origin: (..., 2)`` (a state to be
        joined to the tree) relaxes it near that state the way the root does."""
        slope = self.config.clearance_slope
        need = np.minimum(self.config.clearance,
                          self.root_clearance + slope * np.linalg.norm(points - self.root, axis=-1))
        if origin is not None:
            need = np.minimum(need, self.map(origin) + slope * np.linalg.norm(points - origin, axis=-1))
        return need - 1e-6

    def segments_allowed(self, starts: np.ndarray, ends: np.ndarray, relax_at_start: bool = False) -> np.ndarray:
        """``starts, ends: (N, 2)`` -> ``(N,) bool``: every point along each segment allowed."""
        longest = np.linalg.norm(ends - starts, axis=-1).max(initial=0)
        t = np.linspace(0, 1, max(2, int(np.ceil(longest / self.config.check)) + 1), dtype=np.float32)
        points = starts[:, None] + t[None, :, None] * (ends - starts)[:, None]
        origin = np.broadcast_to(starts[:, None], points.shape) if relax_at_start else None
        return (self.map(points) >= self.required(points, origin)).all(-1)

    def escape(self, states: np.ndarray) -> np.ndarray:
        """Unit directions ``(N, 2)`` up the clearance map: away from the nearest forbidden mode."""
        h = self.maps.resolution * 2
        dx = self.map(states + [h, 0]) - self.map(states - [h, 0])
        dy = self.map(states + [0, h]) - self.map(states - [0, h])
        gradient = np.stack([dx, dy], axis=-1)
        return gradient / np.maximum(np.linalg.norm(gradient, axis=-1, keepdims=True), 1e-9)


def grow_tree(region: FreeSpaceRegion, bounds: np.ndarray, config: PlannerConfig, seed: int,
              batch: int = 64, max_rounds: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """An RRT from ``region.root``: ``nodes: (N, 2)`` and ``parents: (N,)`` (the root's is -1)."""
    rng = np.random.default_rng(seed)
    nodes, parents = [np.asarray(region.root, dtype=np.float32)], [-1]
    for _ in range(max_rounds):
        if len(nodes) >= config.nodes:
            break
        tree = np.asarray(nodes)
        samples = rng.uniform(bounds[:, 0], bounds[:, 1], size=(batch, 2)).astype(np.float32)
        nearest = np.argmin(((samples[:, None] - tree[None]) ** 2).sum(-1), axis=1)
        delta = samples - tree[nearest]
        length = np.linalg.norm(delta, axis=-1, keepdims=True)
        new = tree[nearest] + delta * np.minimum(1.0, config.step / np.maximum(length, 1e-9))
        ok = region.segments_allowed(tree[nearest], new)
        for point, parent in zip(new[ok], nearest[ok]):
            nodes.append(point)
            parents.append(int(parent))
    return np.asarray(nodes, dtype=np.float32), np.asarray(parents)


class PlanningPolicy:
    """One RRT per training seed; episodes of seed s use tree s."""

    name = "glide_planning"

    def __init__(self, classifier, feasibility: np.ndarray, demos: np.ndarray, space: StepSpace,
                 seeds: list[int], config: PlannerConfig = PlannerConfig()):
        self.classifier, self.config, self.space = classifier, config, space
        k = len(feasibility)
        self.feasibility = feasibility
        self.step_ok = forward_steps(feasibility)
        demo_modes = classifier.predict(demos)
        self.attractors = pseudo_attractors(demos, demo_modes, k).astype(np.float32)
        self.centroids = np.stack([demos[demo_modes == m].mean(0) if (demo_modes == m).any() else self.attractors[m]
                                   for m in range(k)]).astype(np.float32)
        self.clearance = ClearanceMaps(classifier, space.bounds, self.step_ok, config.resolution)
        self.region = FreeSpaceRegion(self.clearance, self.attractors[0], config)
        grown = [grow_tree(self.region, space.bounds, config, seed) for seed in seeds]
        size = max(len(nodes) for nodes, _ in grown)
        self.nodes = np.stack([np.pad(n, ((0, size - len(n)), (0, 0)), constant_values=np.inf) for n, _ in grown])
        self.parents = np.stack([np.pad(p, (0, size - len(p)), constant_values=-1) for _, p in grown])
        self.costs = np.stack([_costs_to_root(n, p) for n, p in zip(self.nodes, self.parents)])

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        self.members = members
        self.modes = np.zeros(len(states), dtype=np.int64)  # every episode starts in the plan's first mode
        self.target = np.full(len(states), -1)  # the tree node an episode heads for (-1: none)
        self.expected = states.copy()
        self._join(np.arange(len(states)), states)

    def _join(self, index: np.ndarray, states: np.ndarray) -> None:
        """Points episodes ``index`` at the cheapest tree node reachable by one allowed segment."""
        trees, c = self.members[index], self.config.candidates
        for start in range(0, len(index), 512):
            rows = slice(start, start + 512)
            nodes = self.nodes[trees[rows]]  # (B, N, 2)
            dist = np.linalg.norm(nodes - states[rows, None], axis=-1)
            near = np.argpartition(dist, min(c, dist.shape[1] - 1), axis=1)[:, :c]
            b, k = near.shape  # k < c where the trees are smaller than c
            ends = np.take_along_axis(nodes, near[..., None], axis=1)
            real = np.isfinite(ends).all(-1)  # not the padding of a tree smaller than the largest
            ends = np.where(real[..., None], ends, states[rows, None])
            ok = real & self.region.segments_allowed(np.repeat(states[rows], k, axis=0), ends.reshape(-1, 2),
                                                     relax_at_start=True).reshape(b, k)
            # from inside a forbidden mode the way out is the shortest one (``escape``), not
            # a segment toward the tree, which may cross the mode's true extent
            ok &= self.region.map(states[rows])[:, None] >= 0
            score = np.where(ok, np.take_along_axis(dist, near, 1) + self.costs[trees[rows, None], near], np.inf)
            best = np.argmin(score, axis=1)
            self.target[index[rows]] = np.where(np.isfinite(score[np.arange(b), best]), near[np.arange(b), best], -1)

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        previous = self.modes[index]
        jumped = np.linalg.norm(states - self.expected[index], axis=-1) > 2 * self.space.max_step  # an external push
        predicted = self.classifier.predict(states)
        modes = track_modes(previous, predicted, jumped, self.feasibility)
        thrown_back = (modes == 0) & ((previous != 0) | jumped)
        if thrown_back.any():
            self._join(index[thrown_back], states[thrown_back])
        self.modes[index] = modes
        actions = np.zeros_like(states)
        free = modes == 0
        actions[free] = self._follow_tree(index[free], states[free])
        actions[~free] = self._potential_field(states[~free], modes[~free], predicted[~free])
        self.expected[index] = states + actions
        return actions

    def _follow_tree(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        """A step along the tree toward the root; an episode not joined to the tree yet steps
        away from the nearest forbidden mode and tries to join again."""
        lost = self.target[index] < 0
        if lost.any():
            self._join(index[lost], states[lost])
            lost = self.target[index] < 0
        actions = np.zeros_like(states)
        actions[lost] = self.space.max_step * self.region.escape(states[lost])
        actions[~lost] = self._along_tree(index[~lost], states[~lost])
        return actions

    def _along_tree(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        trees, target = self.members[index], self.target[index]
        goal = self.nodes[trees, target]
        delta = goal - states
        dist = np.linalg.norm(delta, axis=-1)
        reached = dist <= self.space.max_step
        parent = self.parents[trees, target]
        at_root = reached & (parent < 0)
        self.target[index[reached & ~at_root]] = parent[reached & ~at_root]
        actions = np.where(reached[:, None], delta, self.space.max_step * delta / np.maximum(dist[:, None], 1e-9))
        if at_root.any():  # the root is the entry into mode 1: keep heading into it
            ones = np.ones(int(at_root.sum()), dtype=np.int64)
            actions[at_root] = self._potential_field(states[at_root], ones, ones)
        return actions

    def _potential_field(self, states: np.ndarray, modes: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """A full step toward each mode's attractor (once there, on toward the next mode's
        demo states), turned until it lands in a mode allowed next, or stays in the
        predicted one."""
        goals = self.attractors[modes]
        near = np.linalg.norm(goals - states, axis=-1) < 3 * self.space.max_step
        onward = np.minimum(modes + 1, len(self.centroids) - 1)
        goals[near] = self.centroids[onward[near]]
        steps = self.space.max_step * unit_toward(states, goals)
        return guard_steps(self.classifier, states, steps, modes, predicted, self.step_ok, np.zeros(len(states)),
                           turn_degrees=self.config.turn_degrees)[0]


def _costs_to_root(nodes: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Path length from each node to the root along parent links (padding: inf)."""
    costs = np.full(len(nodes), np.inf)
    valid = np.isfinite(nodes[:, 0])
    costs[0] = 0.0
    for i in range(1, len(nodes)):  # parents always precede their children
        if valid[i]:
            costs[i] = costs[parents[i]] + float(np.linalg.norm(nodes[i] - nodes[parents[i]]))
    return costs
