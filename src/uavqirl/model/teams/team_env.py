"""The PettingZoo environment of a team of UAVs: `TeamUplinkEnv`, a ``ParallelEnv``.

Every step is `uavqirl.model.teams.team.team_step` (compiled), the one definition of a joint step
that the two-UAV planner and the team learners run too. `uavqirl.multi.parallel_env` is the
public way to make one.
"""

from __future__ import annotations

import functools
import itertools
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import FLYING, OBSERVATIONS, TeamModel, build_team_model, new_buffers
from uavqirl.model.uav.env import (
    BLOCKED_RGB,
    CELL_PX,
    DESTINATION_RGB,
    NO_FLY_RGB,
    START_RGB,
    USER_BORDER_RGB,
    USER_RGB,
)
from uavqirl.model.uav.mdp import ACTIONS
from uavqirl.model.world.fading import fading_generator

__all__ = ["OBSERVATIONS", "UAV_RGB", "TeamUplinkEnv"]

UAV_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 60, 40), (40, 120, 230), (250, 190, 20), (150, 60, 200), (30, 170, 90),
    (240, 110, 190), (120, 80, 30), (0, 190, 190))
"""The UAVs' colours in ``rgb_array`` frames (UAV j takes entry j modulo 8)."""

_GREY = np.array([[40, 40, 40], [225, 225, 225]], dtype=np.float64)  # heat map: dark to light


class TeamUplinkEnv(ParallelEnv):  # type: ignore[misc]
    """A team of UAV base stations over one grid, as a PettingZoo ``ParallelEnv``.

    Agents ``uav_0``, ``uav_1``, ...: UAV j flies from the j-th ``uav.start_m`` to the j-th
    ``uav.destination_m`` of the scenario. Every agent acts in every step (`Discrete(4)`: 0
    forward +y, 1 backward -y, 2 left -x, 3 right +x), and the joint step applies the team's
    rules (`uavqirl.model.teams.team`): collisions rebound, users associate with the serving UAV of
    highest expected rate.

    Observations (``observation``):

    - ``"own"`` (default): `Discrete(n_states)`, the agent's own state as in the single-UAV
      environment: its cell ``ix * N2 + iy``, plus ``N1 * N2`` when homebound under ``arrive``;
    - ``"others"``: `MultiDiscrete`, the own state followed by each other UAV's cell (in index
      order), ``N1 * N2`` for a UAV that has arrived or failed.

    Rewards: each agent's own reward of the step (its users' rates, the bonus, the boundary
    reward or ``-bonus``); the team reward is their sum (info ``team_reward``). An agent that
    arrives, or fails under ``arrive``, is terminated and leaves ``agents``; when the step
    budget runs out, the agents still flying are truncated.

    Infos per agent: ``cell`` ([ix, iy]), ``position_m`` ([x, y, H]), ``rebounded`` (and its
    single-env name ``bumped``), ``arrived``, ``failed``, ``rate_bps`` (the rates of the users
    it served in the step, summed; 0 when it served none), ``served_users`` (their indices),
    ``steps_left`` and ``team_reward``.

    ``reset(seed=...)`` seeds ``np_random`` (the dynamics are deterministic) and, with
    sampled-fading rewards, the fading stream ``fading_np_random``
    (`uavqirl.model.world.fading.fading_generator` of the seed, as in the single-UAV environment;
    every step every user draws from it in index order, and a served user's rate is the
    drawn one). ``render_mode``:
    ``"ansi"`` (a text grid: digit j marks UAV j, ``S``/``D`` starts and destinations, ``*``
    users, ``#`` cells blocked by a city map) or ``"rgb_array"`` (a grey heat map of R, blocked
    cells dark grey and no-fly cells red on a map, each UAV's start framed and its destination
    framed in its colour, its path and its disc in its colour, users as white squares).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - PettingZoo reads it from the class
        "name": "uavqirl_team_v0", "render_modes": ["ansi", "rgb_array"], "render_fps": 4,
        "is_parallelizable": True}

    def __init__(self, scenario: str | Path | Scenario = "paper-env1",
                 formulation: str | None = None, render_mode: str | None = None,
                 observation: str = "own") -> None:
        sc = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: must be None, 'ansi' or "
                             "'rgb_array'")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation = {observation!r}: must be 'own' or 'others'")
        self.scenario = sc
        self.render_mode = render_mode
        self.observation = observation
        self.model: TeamModel = build_team_model(sc, formulation, pair_table=False)
        self.formulation = self.model.formulation
        u = self.model.n_uavs
        self.possible_agents = [f"uav_{j}" for j in range(u)]
        self.agents: list[str] = []
        self._out = new_buffers(u, len(sc.users))
        n_states = self.model.models[0].n_states
        n = sc.n_cells
        self._spaces: dict[str, spaces.Space[Any]] = {
            a: (spaces.Discrete(n_states) if observation == "own"
                else spaces.MultiDiscrete([n_states] + [n + 1] * (u - 1)))
            for a in self.possible_agents}
        self._action_space = spaces.Discrete(len(ACTIONS))
        self._cells = self.model.starts.copy()
        self._status = np.zeros(u, np.int8)
        self._states = self.model.initial_states()
        self._left = self.model.max_steps
        self._paths: list[list[int]] = [[int(c)] for c in self._cells]
        self.np_random, _ = seeding.np_random(None)
        self.fading_np_random: np.random.Generator | None = None  # sampled fading's stream

    @functools.cache  # noqa: B019 - one space object per agent, as required
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """The agent's observation space (see the class docstring)."""
        return self._spaces[agent]

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        """`Discrete(4)`: 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x)."""
        return self._action_space

    def _observe(self, j: int) -> Any:
        if self.observation == "own":
            return int(self._states[j])
        n = self.scenario.n_cells
        others = [int(self._cells[i]) if self._status[i] == FLYING else n
                  for i in range(self.model.n_uavs) if i != j]
        return np.array([int(self._states[j]), *others], dtype=np.int64)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Every UAV at its start with floor(E/T) steps left.

        ``options`` is accepted and ignored (PettingZoo's API test passes some).
        """
        if seed is not None or not hasattr(self, "_seeded"):
            self.np_random, _ = seeding.np_random(seed)
            self._seeded = True
            if self.model.arrays.fading.sampled:
                self.fading_np_random = fading_generator(seed)
        self.agents = list(self.possible_agents)
        self._cells = self.model.starts.copy()
        self._status[:] = FLYING
        self._states = self.model.initial_states()
        self._left = self.model.max_steps
        self._paths = [[int(c)] for c in self._cells]
        out = self._out
        out.reward[:] = 0.0
        out.rebounded[:] = False
        out.arrived[:] = False
        out.serving[:] = -1
        out.cell[:] = self._cells
        out.status[:] = FLYING
        observations = {a: self._observe(j) for j, a in enumerate(self.possible_agents)}
        infos = {a: self._info(j, 0.0) for j, a in enumerate(self.possible_agents)}
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[
            dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        """One joint step: ``actions`` has an action for every agent in ``agents``."""
        if not self.agents:
            raise RuntimeError("TeamUplinkEnv: the episode has ended; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        acts = np.zeros(self.model.n_uavs, np.int64)
        for j, agent in enumerate(self.possible_agents):
            if agent in self.agents:
                a = actions[agent]
                if not self._action_space.contains(a):
                    raise ValueError(f"actions[{agent!r}] = {a!r}: must be an integer in 0..3")
                acts[j] = int(a)
        before = list(self.agents)
        total, _, truncated = self.model.step(self._cells, self._status, self._left, acts,
                                              self._out, self.fading_np_random)
        out = self._out
        self._left -= 1
        self._cells = out.cell.copy()
        self._status = out.status.copy()
        self._states = out.state.copy()
        rewards, terms, truncs, obs, infos = {}, {}, {}, {}, {}
        for j, agent in enumerate(self.possible_agents):
            if agent not in before:
                continue
            self._paths[j].append(int(self._cells[j]))
            rewards[agent] = float(out.reward[j])
            terms[agent] = bool(out.status[j] != FLYING)
            truncs[agent] = bool(truncated and out.status[j] == FLYING)
            obs[agent] = self._observe(j)
            infos[agent] = self._info(j, total)
        self.agents = [a for a in before if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def _info(self, j: int, team_reward: float) -> dict[str, Any]:
        out = self._out
        cell = int(self._cells[j])
        ix, iy = self.scenario.unflat(cell)
        x, y = self.scenario.cell_centre_m((ix, iy))
        served = [int(k) for k in np.flatnonzero(out.serving == j)]  # empty unless serving
        return {
            "cell": [int(ix), int(iy)],
            "position_m": [float(x), float(y), float(self.scenario.altitude_m)],
            "rebounded": bool(out.rebounded[j]),
            "bumped": bool(out.rebounded[j]),
            "arrived": bool(out.arrived[j]),
            "failed": bool(self._status[j] == 2),
            "rate_bps": float(out.reward[j]) if served else 0.0,
            "served_users": served,
            "steps_left": int(self._left),
            "team_reward": float(team_reward),
        }

    # -- rendering ----------------------------------------------------------------------------
    def render(self) -> str | NDArray[np.uint8] | None:
        """A frame in the ``render_mode`` given at construction (class docstring)."""
        if self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            return self._render_ansi()
        return self._render_rgb()

    def _users_in_area(self) -> list[tuple[float, float]]:
        (x0, x1), (y0, y1) = self.scenario.x_m, self.scenario.y_m
        return [u.position_m for u in self.scenario.users
                if x0 <= u.position_m[0] <= x1 and y0 <= u.position_m[1] <= y1]

    def _render_ansi(self) -> str:
        sc = self.scenario
        n1, n2 = sc.cells
        starts, dests = set(sc.uav_start_cells()), set(sc.uav_destination_cells())
        users = {sc.cell_of(p) for p in self._users_in_area()}
        here = {sc.unflat(int(self._cells[j])): j for j in range(self.model.n_uavs)
                if self._status[j] == FLYING}
        free = sc.free_cells()
        lines = []
        for iy in reversed(range(n2)):
            row = []
            for ix in range(n1):
                cell = (ix, iy)
                mark = ("S" if cell in starts else "D" if cell in dests
                        else "*" if cell in users else "#" if not free[cell] else ".")
                row.append(f"[{here[cell] % 10}]" if cell in here else f" {mark} ")
            lines.append("".join(row))
        status = ", ".join(
            f"uav_{j} " + ("arrived" if s == 1 else "failed" if s == 2 else
                           "[{}, {}]".format(*sc.unflat(int(self._cells[j]))))
            for j, s in enumerate(self._status))
        lines.append(f"step {self.model.max_steps - self._left}/{self.model.max_steps}  "
                     f"{status}")
        return "\n".join(lines) + "\n"

    def _pixel(self, cell: int) -> tuple[int, int]:
        ix, iy = self.scenario.unflat(cell)
        return ((self.scenario.cells[1] - 1 - iy) * CELL_PX + CELL_PX // 2,
                ix * CELL_PX + CELL_PX // 2)

    def _render_rgb(self) -> NDArray[np.uint8]:
        sc = self.scenario
        field = sc.reward_field()
        lo, hi = float(field.min()), float(field.max())
        t = (field - lo) / (hi - lo) if hi > lo else np.full(field.shape, 0.5)
        rgb = _GREY[0] + t[..., None] * (_GREY[1] - _GREY[0])
        city = sc.city_map
        if city is not None:  # blocked cells dark grey, no-fly zones red
            rgb[~sc.free_cells()] = BLOCKED_RGB
            rgb[city.no_fly] = NO_FLY_RGB
        image = np.round(rgb[:, ::-1, :].transpose(1, 0, 2)).astype(np.uint8)
        img = np.repeat(np.repeat(image, CELL_PX, axis=0), CELL_PX, axis=1)
        for j in range(self.model.n_uavs):
            colour = UAV_RGB[j % len(UAV_RGB)]
            for cell, frame in ((self.model.models[j].start, START_RGB),
                                (self.model.models[j].destination, DESTINATION_RGB)):
                r, c = self._pixel(cell)
                tile = img[r - CELL_PX // 2:r + CELL_PX // 2, c - CELL_PX // 2:c + CELL_PX // 2]
                tile[:3] = tile[-3:] = frame
                tile[:, :3] = tile[:, -3:] = colour
            path = self._paths[j]
            for a, b in itertools.pairwise(path):
                (ra, ca), (rb, cb) = self._pixel(a), self._pixel(b)
                img[min(ra, rb) - 1:max(ra, rb) + 2, min(ca, cb) - 1:max(ca, cb) + 2] = colour
        (x0, x1), (y0, y1) = sc.x_m, sc.y_m
        height, width = img.shape[:2]
        for ux, uy in self._users_in_area():
            r = min(int((y1 - uy) / (y1 - y0) * height), height - 1)
            c = min(int((ux - x0) / (x1 - x0) * width), width - 1)
            img[max(r - 3, 0):r + 4, max(c - 3, 0):c + 4] = USER_BORDER_RGB
            img[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = USER_RGB
        yy, xx = np.mgrid[:CELL_PX, :CELL_PX] - CELL_PX // 2
        disc = yy ** 2 + xx ** 2 <= (0.3 * CELL_PX) ** 2
        for j in range(self.model.n_uavs):
            if self._status[j] != FLYING:
                continue
            r, c = self._pixel(int(self._cells[j]))
            tile = img[r - CELL_PX // 2:r + CELL_PX // 2, c - CELL_PX // 2:c + CELL_PX // 2]
            tile[disc] = UAV_RGB[j % len(UAV_RGB)]
        return img

    def close(self) -> None:
        """Nothing to release."""
