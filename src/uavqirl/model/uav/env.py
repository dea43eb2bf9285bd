"""The Gymnasium environment ``uavqirl/UAVUplink-v0``: a UAV base station flying a grid.

The dynamics are the scenario's `uavqirl.model.uav.mdp.Model`, built once; `UAVUplinkEnv.step` only
looks transitions up through `Model.step` (`uavqirl.model.uav.mdp.step_rule`, the one definition of
a step, which the learners' kernels compile). Planners read ``env.unwrapped.model`` (or, under
the `paper` formulation, the FrozenLake-style table ``env.unwrapped.P``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from uavqirl.model.limits import check_memory, env_bytes, grid_where, model_bytes
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import ACTIONS, Model, build_model, resolve_formulation
from uavqirl.model.world.fading import fading_generator, sampled_step_reward

ENV_ID = "uavqirl/UAVUplink-v0"
"""The Gymnasium id of `UAVUplinkEnv`."""

CELL_PX = 24
"""Side of one cell in ``rgb_array`` frames, in pixels."""

# rgb_array colours. The heat map runs from dark blue (lowest rate) through purple and orange to
# yellow (highest rate); the markers use colours that ramp never takes.
_HEAT_RAMP = np.array(
    [[13, 8, 135], [126, 3, 168], [204, 71, 120], [248, 149, 64], [240, 249, 33]],
    dtype=np.float64,
)
START_RGB = (40, 220, 70)
DESTINATION_RGB = (0, 190, 255)
TRAJECTORY_RGB = (255, 255, 255)
UAV_RGB = (0, 0, 0)
USER_RGB = (255, 255, 255)
USER_BORDER_RGB = (0, 0, 0)
BLOCKED_RGB = (64, 64, 64)
"""A building cell the UAV cannot enter (at least as tall as it flies), on a city map."""
NO_FLY_RGB = (210, 25, 25)
"""A no-fly cell, on a city map."""
LOW_BUILDING_RGB = (150, 150, 150)
"""The outline of a building lower than the UAV (it flies over it)."""
LANDING_RGB = (40, 80, 255)
"""The border of a start/landing zone."""
_FRAME_PX = 3  # thickness of the start and destination frames
_PATH_PX = 3  # thickness of the trajectory line
_TILE_D2 = np.add.outer((np.arange(CELL_PX) - CELL_PX // 2) ** 2,
                        (np.arange(CELL_PX) - CELL_PX // 2) ** 2)
_UAV_RIM = _TILE_D2 <= (0.32 * CELL_PX) ** 2  # the UAV: a disc with a rim, on its cell's tile
_UAV_DISC = _TILE_D2 <= (0.24 * CELL_PX) ** 2

Transition = tuple[float, int, float, bool]
"""One entry of ``P[s][a]``: (probability, next state, reward, terminated)."""


class UAVUplinkEnv(gym.Env[int | np.int64, int | np.int64]):
    """A UAV-mounted base station collecting uplink data from ground users, on a grid.

    ## Description
    The paper's system (Li, Aghvami, Dong, "Intelligent Trajectory Planning in UAV-mounted
    Wireless Networks: A Quantum-Inspired Reinforcement Learning Perspective", IEEE WCL 2021): a
    UAV flies at altitude H over a rectangular area split into N1 x N2 cells, one cell per slot
    of T seconds, from a start cell to a destination cell, within a flight time E. Over each cell
    it collects the sum rate R = sum_k w_k log2(1 + Gamma_k) of the ground users (free-space path
    loss, eq. (1); SNR, eq. (2)). The scenario (`uavqirl.Scenario`, a TOML file or preset) sets
    the area, the users, the channel and the rewards. Transitions are deterministic.

    ## Action Space
    `Discrete(4)`:

    - 0: forward (+y)
    - 1: backward (-y)
    - 2: left (-x)
    - 3: right (+x)

    A move that would leave the area, or enter a blocked cell of a city map (a no-fly zone, a
    building at least as tall as the UAV), is a rebound: the UAV stays in its cell for the slot.

    ## Observation Space
    `Discrete(model.n_states)`. Under the `paper` formulation the observation is the cell,
    ``ix * N2 + iy`` (N1 * N2 values). Under `arrive` it is ``ix * N2 + iy + N1 * N2 *
    homebound`` (2 * N1 * N2 values), where ``homebound = slack <= 1``, ``slack = steps_left -
    d(cell)`` and d is the fewest steps to the destination through free cells (the
    Manhattan distance in cells without a city map).

    ## Starting State
    The cell of the scenario's ``uav.start_m``, with floor(E/T) steps left. The dynamics use no
    randomness: ``reset(seed=...)`` seeds ``np_random`` for the Gymnasium contract, and, where
    the scenario samples fading rewards, the fading stream (see Rewards).

    ## Rewards
    In physical units (floats), as in `uavqirl.model.uav.mdp`:

    - a move into a cell s' inside the area: R(s'), the sum rate there, in bit/s;
    - a move into the destination: the bonus ``destination_factor * max_s R(s)`` instead;
    - a rebound: ``rewards.boundary`` (bit/s, may be negative);
    - under `arrive`, a move that fails the mission (see Episode End): ``-bonus`` (the bonus
      repaid) instead of its usual reward; `arrive` therefore needs ``destination_factor > 0``.

    With ``channel.fading_rewards = "sampled"`` every step draws each user's fading, in index
    order (`uavqirl.model.world.fading.sampled_sum_rate`: under ``los = "expected-rate"`` first its
    LoS state, then its gain), from the fading stream ``fading_np_random``:
    `uavqirl.model.world.fading.fading_generator` of the seed given to `reset` (the seed's first
    child seed sequence, apart from ``np_random``), kept across resets without a seed, from
    fresh entropy if the first reset has none. A move into a cell (neither a rebound nor the
    episode's end) then earns the instantaneous sum rate drawn there instead of R(s'); the
    bonus, the boundary and failure rewards are unchanged. The reward's expectation is the
    expected reward, and ``P`` holds the expected rewards. A learner of this package trained
    with seed s draws the same fading as this environment reset with seed s.

    ## Episode End
    - Termination: the UAV arrives at the destination, also on the last allowed step; under
      `arrive`, also a move after which the destination cannot be reached in the steps left
      (mission failure, rewarded ``-bonus``).
    - Truncation: floor(E/T) steps have passed without termination (never under `arrive`).

    Exactly one of the two flags is set when an episode ends. The environment sets truncation
    itself: it is registered without ``max_episode_steps``, so `gymnasium.make` adds no
    `TimeLimit` wrapper (which would set both flags on a last-step arrival). Stepping an ended
    episode raises `RuntimeError`: call `reset()` first.

    ## Information
    `reset()` and `step()` return a new dict with:

    - ``cell``: ``[ix, iy]`` (ints), the UAV's cell;
    - ``position_m``: ``[x, y, H]`` (floats), that cell's centre at the flight altitude;
    - ``rate_bps``: R of that cell (bit/s), whatever the reward was (with sampled fading
      rewards, after a step: the instantaneous sum rate drawn there);
    - ``bumped``: whether this step was a rebound (False after `reset`);
    - ``steps_left``: steps remaining in the episode;
    - ``arrived``: whether the UAV has reached the destination.

    ## Model
    ``env.unwrapped.model`` is the `uavqirl.model.uav.mdp.Model` that `step` reads; ``reward_field``
    is R as an (N1, N2) array in bit/s, indexed ``[ix][iy]``. Under `paper`, ``P[s][a]`` is
    ``[(1.0, next_state, reward, terminated)]`` as in FrozenLake (truncation, which depends on
    the step count, is not in it). Under `arrive` the transition depends on the steps left (the
    homebound bit and the failure rule), which the observation does not determine, so no exact
    ``P`` over observations exists: reading ``P`` raises `AttributeError`; use
    ``model.step(cell, steps_left, action)`` instead.

    ## Rendering
    - ``"ansi"``: a text grid, y increasing upwards (top line iy = N2 - 1), three characters a
      cell: ``S`` start, ``D`` destination, ``*`` a cell with a user; on a city map ``#`` a
      building the UAV cannot enter, ``X`` a no-fly cell, ``b`` a building it flies over, ``L``
      a landing zone; ``.`` otherwise (in that order of precedence); the UAV's cell is in
      brackets, e.g. ``[S]``. A last line gives the step, cell, rate and last action.
    - ``"rgb_array"``: a uint8 image of shape (N2 * 24, N1 * 24, 3), y upwards: the rate heat map
      (dark blue lowest to yellow highest, scaled over the free cells), on a city map a
      blocking building's cells dark grey (`BLOCKED_RGB`), no-fly cells red (`NO_FLY_RGB`), a
      lower building outlined in grey and the landing zones' border blue, then a green frame
      on the start cell and a light-blue one on the destination, users as white squares with a
      black border, the trajectory so far as a white line and the UAV as a black disc with a
      white rim.

    ## Arguments
    ```python
    import gymnasium as gym
    import uavqirl  # registers the id

    env = gym.make("uavqirl/UAVUplink-v0", scenario="paper-env1", formulation=None,
                   render_mode=None)
    ```

    - ``scenario``: a preset name (``"paper-env1"``, ``"paper-env2"``, ...), a path to a
      scenario TOML file, or a `uavqirl.Scenario`.
    - ``formulation``: ``"paper"`` or ``"arrive"``; None takes the scenario's ``[mdp]``
      formulation (default ``"paper"``). `arrive` raises `ValueError` where
      ``destination_factor`` is 0.
    - ``render_mode``: None, ``"ansi"`` or ``"rgb_array"``.

    ## Version History
    - v0: Initial version.
    """

    # Gymnasium declares `metadata` an instance attribute of Env, so it cannot be a ClassVar.
    metadata: dict[str, Any] = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}  # noqa: RUF012
    # Discrete spaces sample np.int64; `reset` and `step` return observations as Python ints.
    observation_space: spaces.Discrete
    action_space: spaces.Discrete

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper-env1",
        formulation: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(scenario, Scenario):
            self.scenario = scenario
        elif isinstance(scenario, str | Path):
            self.scenario = Scenario.load(scenario)
        else:
            raise TypeError(
                f"scenario = {scenario!r}: must be a preset name, a path to a scenario TOML "
                "file or a uavqirl.Scenario"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r}: must be None or one of "
                + ", ".join(repr(m) for m in self.metadata["render_modes"])
            )
        self.render_mode = render_mode
        sc = self.scenario
        paper = resolve_formulation(sc, formulation) == "paper"
        check_memory(model_bytes(sc.n_cells) + env_bytes(sc.n_cells, paper),
                     grid_where(sc.source, sc.cells),
                     "the environment (its model" + (" and its transition table P)" if paper
                                                     else ")"))
        self.model: Model = build_model(self.scenario, formulation)
        self.formulation = self.model.formulation
        self.observation_space = spaces.Discrete(self.model.n_states)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self._P = self._transition_table() if self.formulation == "paper" else None
        self._background: NDArray[np.uint8] | None = None
        # Episode state; `_ended` is None before the first reset.
        self._cell = self.model.start
        self._steps_left = self.model.max_steps
        self._ended: bool | None = None
        self._bumped = False
        self._arrived = False
        self._last_action: int | None = None
        self._trajectory: list[int] = [self.model.start]
        self._rate = float(self.model.reward_field[self.model.start])
        self.fading_np_random: np.random.Generator | None = None  # the fading stream

    # -- the model ----------------------------------------------------------------------------
    @property
    def P(self) -> dict[int, dict[int, list[Transition]]]:  # FrozenLake's name
        """FrozenLake-style table ``P[s][a] = [(1.0, next_state, reward, terminated)]``.

        Only under the `paper` formulation; see the class docstring (## Model).
        """
        if self._P is None:
            raise AttributeError(
                f"P is defined for the 'paper' formulation only: under {self.formulation!r} a "
                "transition depends on the steps left, which the observation does not "
                "determine; use env.unwrapped.model.step(cell, steps_left, action)"
            )
        return self._P

    @property
    def reward_field(self) -> NDArray[np.float64]:
        """The sum rate R of each cell in bit/s, shape (N1, N2), indexed [ix][iy] (read-only)."""
        return self.model.reward_field.reshape(self.scenario.cells)

    def _transition_table(self) -> dict[int, dict[int, list[Transition]]]:
        # Under `paper` the state is the cell and termination does not depend on the steps left
        # (max_steps + 1 steps left: no truncation enters the table).
        table: dict[int, dict[int, list[Transition]]] = {}
        for s in range(self.model.n_cells):
            table[s] = {}
            for a in range(len(ACTIONS)):
                res = self.model.step(s, self.model.max_steps + 1, a)
                table[s][a] = [(1.0, res.state, res.reward, res.terminated)]
        return table

    # -- the Gymnasium API --------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Start an episode at the start cell with floor(E/T) steps left.

        ``seed`` seeds ``np_random`` (the dynamics use no randomness); ``options`` takes no
        keys.
        """
        if options:
            raise ValueError(f"options = {options!r}: UAVUplinkEnv.reset takes no options")
        super().reset(seed=seed)
        if self.model.fading.sampled and (seed is not None or self.fading_np_random is None):
            self.fading_np_random = fading_generator(seed)
        self._cell = self.model.start
        self._steps_left = self.model.max_steps
        self._ended = False
        self._bumped = False
        self._arrived = False
        self._last_action = None
        self._trajectory = [self.model.start]
        self._rate = float(self.model.reward_field[self.model.start])
        return int(self.model.initial_state()), self._info()

    def step(self, action: int | np.integer[Any]) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Fly one slot: ``action`` is 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right."""
        if self._ended is None:
            raise RuntimeError("UAVUplinkEnv: call reset() before step()")
        if self._ended:
            raise RuntimeError(
                "UAVUplinkEnv: the episode has ended (terminated or truncated); call reset() "
                "before step()"
            )
        if not self.action_space.contains(action):
            raise ValueError(f"action = {action!r}: must be an integer in 0..3 "
                             "(0 forward, 1 backward, 2 left, 3 right)")
        a = int(action)
        res = self.model.step(self._cell, self._steps_left, a)
        reward = res.reward
        if self.fading_np_random is None:
            self._rate = float(self.model.reward_field[res.cell])
        else:  # sampled fading: every step draws
            reward, self._rate = sampled_step_reward(self.model.fading, res.cell,
                                                     self.fading_np_random, res.reward,
                                                     res.bumped, res.terminated, 1.0)
        self._cell = res.cell
        self._steps_left -= 1
        self._bumped = res.bumped
        self._arrived = res.arrived
        self._last_action = a
        self._ended = res.terminated or res.truncated
        self._trajectory.append(res.cell)
        return res.state, reward, res.terminated, res.truncated, self._info()

    def _info(self) -> dict[str, Any]:
        ix, iy = self.scenario.unflat(self._cell)
        x, y = self.scenario.cell_centre_m((ix, iy))
        return {
            "cell": [int(ix), int(iy)],
            "position_m": [float(x), float(y), float(self.scenario.altitude_m)],
            "rate_bps": self._rate,
            "bumped": self._bumped,
            "steps_left": int(self._steps_left),
            "arrived": self._arrived,
        }

    # -- rendering ----------------------------------------------------------------------------
    def render(self) -> str | NDArray[np.uint8] | None:
        """A frame in the ``render_mode`` given at construction (see ## Rendering)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. You can "
                'specify the render_mode at initialization, e.g. gym.make("uavqirl/UAVUplink-v0",'
                ' render_mode="rgb_array")'
            )
            return None
        if self.render_mode == "ansi":
            return self._render_ansi()
        return self._render_rgb()

    def _user_cells(self) -> set[tuple[int, int]]:
        (x0, x1), (y0, y1) = self.scenario.x_m, self.scenario.y_m
        return {
            self.scenario.cell_of(u.position_m)
            for u in self.scenario.users
            if x0 <= u.position_m[0] <= x1 and y0 <= u.position_m[1] <= y1
        }

    def _render_ansi(self) -> str:
        n1, n2 = self.scenario.cells
        start, dest = self.scenario.start_cell, self.scenario.destination_cell
        users = self._user_cells()
        here = self.scenario.unflat(self._cell)
        lines = []
        for iy in reversed(range(n2)):
            row = []
            for ix in range(n1):
                cell = (ix, iy)
                mark = ("S" if cell == start else "D" if cell == dest
                        else "*" if cell in users else self._map_mark(cell))
                row.append(f"[{mark}]" if cell == here else f" {mark} ")
            lines.append("".join(row))
        last = "-" if self._last_action is None else ACTIONS[self._last_action]
        notes = " (rebound)" if self._bumped else " (arrived)" if self._arrived else ""
        lines.append(
            f"step {self.model.max_steps - self._steps_left}/{self.model.max_steps}  "
            f"cell [{here[0]}, {here[1]}]  rate {self.model.reward_field[self._cell]:.6g} bit/s  "
            f"last {last}{notes}"
        )
        return "\n".join(lines) + "\n"

    def _map_mark(self, cell: tuple[int, int]) -> str:
        """A cell's ``ansi`` character on the city map (``.`` off it, or without a map)."""
        city = self.scenario.city_map
        if city is None:
            return "."
        free = self.scenario.free_cells()[cell]
        if city.no_fly[cell]:
            return "X"
        if city.buildings[cell]:
            return "b" if free else "#"
        return "L" if city.landing[cell] else "."

    def _pixel_of_cell(self, cell: int) -> tuple[int, int]:
        """(row, column) of a cell's centre pixel; row 0 is the top (iy = N2 - 1)."""
        ix, iy = self.scenario.unflat(cell)
        return ((self.scenario.cells[1] - 1 - iy) * CELL_PX + CELL_PX // 2,
                ix * CELL_PX + CELL_PX // 2)

    def _heat_map(self) -> NDArray[np.uint8]:
        if self._background is None:
            field = self.reward_field
            free = self.scenario.free_cells()  # every cell without a map
            lo, hi = float(field[free].min()), float(field[free].max())
            t = (field - lo) / (hi - lo) if hi > lo else np.full(field.shape, 0.5)
            stops = np.linspace(0.0, 1.0, len(_HEAT_RAMP))
            rgb = np.stack([np.interp(t, stops, _HEAT_RAMP[:, c]) for c in range(3)], axis=-1)
            # [ix][iy] -> image rows top-down (iy descending), columns ix.
            image = np.round(rgb[:, ::-1, :].transpose(1, 0, 2)).astype(np.uint8)
            self._background = np.repeat(np.repeat(image, CELL_PX, axis=0), CELL_PX, axis=1)
            self._draw_city_map(self._background)
        return self._background

    def _draw_city_map(self, img: NDArray[np.uint8]) -> None:
        """The city map's layers on the heat map (see ## Rendering); nothing without a map."""
        city = self.scenario.city_map
        if city is None:
            return
        n1, n2 = self.scenario.cells
        free = self.scenario.free_cells()
        landing = np.pad(city.landing, 1)
        for ix in range(n1):
            for iy in range(n2):
                r0, c0 = (n2 - 1 - iy) * CELL_PX, ix * CELL_PX
                tile = img[r0:r0 + CELL_PX, c0:c0 + CELL_PX]
                if city.no_fly[ix, iy]:
                    tile[:] = NO_FLY_RGB
                elif city.buildings[ix, iy] and not free[ix, iy]:
                    tile[:] = BLOCKED_RGB
                elif city.buildings[ix, iy]:
                    tile[0] = tile[-1] = tile[:, 0] = tile[:, -1] = LOW_BUILDING_RGB
                if city.landing[ix, iy]:  # the zone's border: edges to a cell outside it
                    if not landing[ix + 1, iy + 2]:
                        tile[:2] = LANDING_RGB
                    if not landing[ix + 1, iy]:
                        tile[-2:] = LANDING_RGB
                    if not landing[ix, iy + 1]:
                        tile[:, :2] = LANDING_RGB
                    if not landing[ix + 2, iy + 1]:
                        tile[:, -2:] = LANDING_RGB

    def _render_rgb(self) -> NDArray[np.uint8]:
        img = self._heat_map().copy()
        n2 = self.scenario.cells[1]
        for cell, colour in ((self.model.start, START_RGB),
                             (self.model.destination, DESTINATION_RGB)):
            r, c = self._pixel_of_cell(cell)
            r0, c0 = r - CELL_PX // 2, c - CELL_PX // 2
            tile = img[r0:r0 + CELL_PX, c0:c0 + CELL_PX]
            tile[:_FRAME_PX] = tile[-_FRAME_PX:] = colour
            tile[:, :_FRAME_PX] = tile[:, -_FRAME_PX:] = colour
        half = _PATH_PX // 2
        for a, b in zip(self._trajectory, self._trajectory[1:], strict=False):
            (ra, ca), (rb, cb) = self._pixel_of_cell(a), self._pixel_of_cell(b)
            img[min(ra, rb) - half:max(ra, rb) + half + 1,
                min(ca, cb) - half:max(ca, cb) + half + 1] = TRAJECTORY_RGB
        (x0, x1), (y0, y1) = self.scenario.x_m, self.scenario.y_m
        height, width = img.shape[:2]
        for u in self.scenario.users:
            ux, uy = u.position_m
            if not (x0 <= ux <= x1 and y0 <= uy <= y1):
                continue
            r = min(int((y1 - uy) / (y1 - y0) * n2 * CELL_PX), height - 1)
            c = min(int((ux - x0) / (x1 - x0) * width), width - 1)
            img[max(r - 3, 0):r + 4, max(c - 3, 0):c + 4] = USER_BORDER_RGB
            img[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = USER_RGB
        r, c = self._pixel_of_cell(self._cell)
        tile = img[r - CELL_PX // 2:r - CELL_PX // 2 + CELL_PX,
                   c - CELL_PX // 2:c - CELL_PX // 2 + CELL_PX]
        tile[_UAV_RIM] = TRAJECTORY_RGB
        tile[_UAV_DISC] = UAV_RGB
        return img


def register_envs() -> None:
    """Register ``uavqirl/UAVUplink-v0`` with Gymnasium (idempotent).

    No ``max_episode_steps``: the environment truncates itself (the cap depends on the scenario),
    so `gymnasium.make` adds no `TimeLimit` wrapper.
    """
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="uavqirl.model.uav.env:UAVUplinkEnv")
