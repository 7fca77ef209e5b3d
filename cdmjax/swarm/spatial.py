"""The spatial layer: how each robot finds the robots it senses, touches and hears.

A computation setting, never part of the model: every choice gives the same outcomes,
bit for bit (tested against all pairs). `Spatial` says which search and with which
capacities; `Spatial.search(n_robots)` gives the step its one neighbour interface, with
two implementations:

- `AllPairs`: every robot against every robot (no lists; the broadcast's (N, N) mask);
- `CellList`: neighbour lists built from a cell list of the arena (cdmjax/swarm/neighbours.py),
  O(N) work per swarm at constant density.

The rays, the contacts and the broadcast each make one query of it (`rays_lists`,
`contact_lists`, `hearing`). A capacity of the cell lists (a list's slots, a row of
cells' robots or senders) can be exceeded, or a list can go stale for the contacts
before a poll rebuilds it: the query then says so for that run (its overflow flag), and
the step carries on with what fits, without a conditional for it. The run's outcome may
then differ from all pairs', so `simulate` runs the runs that overflowed again with
larger capacities (`Spatial.larger`, at last all pairs): a run's outcome does not depend
on the batch it is in, so every result is the one all pairs give.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

# No import that builds JAX arrays (cdmjax.config, the sensors): `devices` imports this
# module, and the commands split the CPU into devices before JAX's backend starts.
from cdmjax.swarm import backend, messaging, neighbours

AUTO, ALL_PAIRS, GRID = "auto", "all_pairs", "grid"
METHODS = (AUTO, ALL_PAIRS, GRID)
# From this swarm size on, "auto" is the cell list (docs/devices.md: all pairs are about
# as fast at 100 robots and slower at 200).
GRID_FROM = 150
# The largest capacity a run that overflowed is run again with before all pairs.
MAX_CAPACITY = 64


@dataclasses.dataclass(frozen=True)
class Spatial:
    """How robots find each other (static; hashable).

    Attributes:
        method: "all_pairs", "grid" (cell lists), or "auto" ("grid" from GRID_FROM robots on).
        slots: slots M of the rays' and the contacts' lists.
        skin: the lists' margin beyond the rays' reach (ray_range + robot_radius), in m;
            a list is rebuilt at a poll once a robot moved half of it.
        capacity: robots a row of three cells of the lists' cell list holds.
        comm_capacity: senders a row of three cells of the broadcast's cell list holds.
    """

    method: str = AUTO
    slots: int = 8
    skin: float = 0.1
    capacity: int = 16
    comm_capacity: int = 32

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"the neighbour search must be one of {METHODS}, got {self.method!r}")
        for name in ("slots", "capacity", "comm_capacity"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not (isinstance(self.skin, (int, float)) and self.skin > 0):
            raise ValueError(f"skin must be positive, got {self.skin!r}")

    def grid(self, n_robots: int) -> bool:
        """Whether a swarm of `n_robots` finds its neighbours by cell lists."""
        return self.method == GRID or (self.method == AUTO and n_robots >= GRID_FROM)

    def search(self, n_robots: int) -> "AllPairs | CellList":
        """The neighbour interface of a swarm of `n_robots`."""
        return CellList(self, n_robots) if self.grid(n_robots) else AllPairs()

    def larger(self, n_robots: int) -> "Spatial":
        """The setting a run that overflowed runs again with: the capacities doubled while
        the larger stays within MAX_CAPACITY and the three rows of cells around a robot
        (3 capacity candidates) could not hold the whole swarm; else all pairs (which
        also cures what no capacity does: a cell narrower than the radius, lists gone
        stale for the contacts)."""
        doubled = 2 * max(self.capacity, self.comm_capacity)
        if not self.grid(n_robots) or doubled > MAX_CAPACITY or 3 * doubled >= n_robots:
            return dataclasses.replace(self, method=ALL_PAIRS)
        return dataclasses.replace(self, method=GRID, slots=min(2 * self.slots, n_robots - 1),
                                   capacity=2 * self.capacity, comm_capacity=2 * self.comm_capacity)


@backend.shared()
def within_range(position: jnp.ndarray, radius) -> jnp.ndarray:
    """(N, N, *batch) bool: robot j's centre within `radius` of robot i's."""
    return neighbours.pairwise_sq_distance(position) <= radius**2


class AllPairs:
    """Every robot against every robot: no lists, no overflow."""

    listed = False

    def initial_lists(self, position, params):
        """The lists a swarm starts with: none."""
        return None

    def rays_lists(self, near, position, params):
        """The lists the rays are traced against at a poll (None: every robot)."""
        return None

    def contact_lists(self, near, position, params):
        """(lists, stale) of the contact solver: every robot, never stale."""
        return None, None

    def hearing(self, position, params, sender, listener):
        """(who hears whom in this round, overflow): the (N, N, *batch) mask, no overflow."""
        return messaging.Heard(mask=messaging.heard_mask(sender, listener, within_range(position, params.comm_range))), None


@dataclasses.dataclass(frozen=True)
class CellList:
    """Neighbour lists from cell lists (cdmjax/swarm/neighbours.py), with `spatial`'s capacities."""

    spatial: Spatial
    n_robots: int
    listed = True

    def _build(self, position, params) -> neighbours.Near:
        s = self.spatial
        return neighbours.build_grid(position, neighbours.radius(params, s.skin), s.slots, params.arena_size,
                                     neighbours.grid_cells(self.n_robots), s.capacity)

    def initial_lists(self, position, params) -> neighbours.Near:
        """The lists a swarm starts with, built at its initial positions."""
        return self._build(position, params)

    def rays_lists(self, near: neighbours.Near, position, params) -> neighbours.Near:
        """The lists at a poll: kept while no robot of the batch moved half the skin since
        they were built (they hold every robot within the rays' reach), else rebuilt.
        Their `overflow` says, per run, whether some robot may be missing."""
        return jax.lax.cond(neighbours.fresh(near, position, 0.5 * self.spatial.skin), lambda: near,
                            lambda: self._build(position, params))

    def contact_lists(self, near: neighbours.Near, position, params):
        """(lists, stale): the lists, and per run whether they may miss a pair in contact
        (a robot moved further than the lists allow for the contact distance since they
        were built, or they overflowed)."""
        margin = 0.5 * (neighbours.radius(params, self.spatial.skin) - 2 * params.robot_radius)
        return near, near.overflow | ~neighbours.fresh_runs(near, position, margin)

    def hearing(self, position, params, sender, listener):
        """(who hears whom in this round, overflow (*batch)): each listener's senders within
        comm_range, from a cell list of the senders."""
        found, overflow = neighbours.within(position, params.comm_range, params.arena_size,
                                            neighbours.grid_cells(self.n_robots), self.spatial.comm_capacity, sender)
        return messaging.Heard(senders=jnp.where(listener[:, None], found, self.n_robots)), overflow
