"""Rendering of the platoon (paper, section 4) and of any lane, with highway-env's road and vehicle graphics.

The road is a highway-env :class:`~highway_env.road.road.Road` with one
:class:`~highway_env.road.lane.StraightLane`, drawn on a
:class:`~highway_env.road.graphics.WorldSurface` by ``RoadGraphics``; the three cars are
highway-env :class:`~highway_env.vehicle.kinematics.Vehicle` objects drawn by
``VehicleGraphics``, one per vehicle of the scenario's lane (automated ones green, humans ahead of
the first automated car blue, the others orange).  On top: the red light at ``p = 0`` (an event's
light at its stop line, red until it turns green), a second lane above for a car that may cut in
(purple; drawn in its lane until its merged indicator is 1, then in the lane), and a bar
for every gap that a constraint row guards (between an automated car and its neighbours), green
when its gap and time-to-collision rows hold and red when violated, with the gap and the smallest
margin of the two rows in metres.  Wrappers may add a second text line through
``env.unwrapped.render_note``: the shield writes its proposed and applied inputs there (yellow
when it intervened).

``rgb_array`` works headless: it draws on an off-screen surface and sets
``SDL_VIDEODRIVER=offscreen`` when the variable is unset (highway-env's own viewer gives black
frames under ``dummy``; this renderer does not use that viewer).  ``human`` opens a pygame window.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from dfmpc.core.errors import ValidationError
from dfmpc.core.scenario import Scenario

#: Colours (RGB): ego, leader, follower.
EGO_COLOR = (50, 200, 0)
LEADER_COLOR = (100, 200, 255)
FOLLOWER_COLOR = (255, 160, 0)
SAFE_COLOR = (60, 220, 60)
UNSAFE_COLOR = (240, 40, 40)
TEXT_COLOR = (255, 255, 255)
NOTE_COLOR = (255, 210, 0)
MERGING_COLOR = (190, 90, 255)


def red_light(scenario: Scenario) -> bool:
    """True for the paper's road frame with the red light at ``p = 0`` (``platoon.red_light``, ``lane.red_light``)."""
    return bool(scenario.lane.red_light) if scenario.lane is not None else False


class PlatoonRenderer:
    """Draws ``(x, o, k)`` of a platoon or lane scenario; returns ``H x W x 3`` uint8 frames (``rgb_array``)."""

    def __init__(
        self, scenario: Scenario, render_mode: str, width: int = 800, height: int = 200, fps: float = 4.0
    ) -> None:
        if render_mode == "rgb_array":
            os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
        from highway_env.road.graphics import WorldSurface
        from highway_env.vehicle.kinematics import Vehicle

        self.scenario = scenario
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.fps = fps
        self._pygame = pygame
        pygame.font.init()
        self._font = pygame.font.Font(None, 18)
        self._screen = None
        self._clock = None
        if render_mode == "human":
            pygame.display.init()
            self._screen = pygame.display.set_mode((self.width, self.height))
            pygame.display.set_caption("dfmpc/Platoon-v0")
            self._clock = pygame.time.Clock()
        self._surface = WorldSurface((self.width, self.height), 0, pygame.Surface((self.width, self.height)))
        if scenario.lane is None:
            raise ValidationError("scenario", "a platoon or lane scenario (rendering draws its cars)", scenario.name)
        self._lane = scenario.lane
        self._road = self._build_road(any(v.lane == 1 for v in scenario.lane.vehicles))
        vehicles = self._lane.vehicles
        first = next(i for i, v in enumerate(vehicles) if v.role == "automated")
        self._cars = []
        for i, v in enumerate(vehicles):
            car = Vehicle(self._road, [0.0, 0.0])
            car.color = EGO_COLOR if v.role == "automated" else (LEADER_COLOR if i < first else FOLLOWER_COLOR)
            if v.lane == 1:
                car.color = MERGING_COLOR
            self._cars.append(car)
        #: the cars of the next lane, and the index in ``o`` of their merged indicators
        self._merging = {
            i: next(e.index for e in self._lane.events if e.vehicle == v.name)
            for i, v in enumerate(vehicles)
            if v.lane == 1
        }
        self._road.vehicles = list(reversed(self._cars))
        self._pairs = self._lane.pair_rows()
        self._stagger = 0

    def _build_road(self, two: bool) -> Any:
        """highway-env's road: the lane at ``y = 0``, and with ``two`` the next lane above it."""
        from highway_env.road.lane import LineType, StraightLane
        from highway_env.road.road import Road, RoadNetwork

        network = RoadNetwork()
        top = LineType.STRIPED if two else LineType.CONTINUOUS_LINE
        lane = StraightLane([-5000.0, 0.0], [5000.0, 0.0], line_types=(top, LineType.CONTINUOUS_LINE), speed_limit=30.0)
        network.add_lane("a", "b", lane)
        if two:
            w = lane.width
            side = (LineType.CONTINUOUS_LINE, LineType.NONE)
            network.add_lane("a", "b", StraightLane([-5000.0, -w], [5000.0, -w], line_types=side, speed_limit=30.0))
        self._lane_width = lane.width
        return Road(network=network, np_random=np.random.RandomState(0), record_history=False)

    def render(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        margins: np.ndarray,
        driver: str = "",
        note: tuple[str, bool] | None = None,
    ) -> np.ndarray | None:
        """One frame; ``note`` is a second text line ``(text, alert)`` (red when ``alert``)."""
        from highway_env.road.graphics import RoadGraphics
        from highway_env.vehicle.graphics import VehicleGraphics

        pygame = self._pygame
        surface = self._surface
        p_x, v_x = float(x[0]) + self._lane.automated[0].stop, float(x[1])
        positions, speeds = self._lane.positions(x, o), self._lane.speeds(x, o)
        # zoom so that the cars and the red light (or the frame's target x = 0) fit, with 12 m around
        left = min(float(positions.min()), 0.0) - 12.0
        right = max(float(positions.max()), 0.0) + 12.0
        surface.scaling = float(np.clip(self.width / (right - left), 1.0, 12.0))
        surface.centering_position = [0.5, 0.5]
        surface.move_display_window_to(np.array([0.5 * (left + right), 0.0]))
        for i, (vehicle, position, speed) in enumerate(zip(self._cars, positions, speeds)):
            vehicle.position[0] = float(position)
            vehicle.speed = float(speed)
            if i in self._merging:  # in the next lane until merged
                vehicle.position[1] = 0.0 if o[self._merging[i]] >= 0.5 else -self._lane_width
        RoadGraphics.display(self._road, surface)
        lights = [e for e in self._lane.events if e.kind == "light"]
        for e in lights:  # an event's light: red until its indicator says green
            self._draw_light(surface, e.position, green=bool(o[e.index] >= 0.5))
        if red_light(self.scenario) and not lights:
            self._draw_light(surface)
        for vehicle in self._road.vehicles:
            VehicleGraphics.display(vehicle, surface, offscreen=self.render_mode != "human")
        self._gap_bars(surface, o, positions, margins)
        worst = float(np.min(margins))
        header = f"k = {k}   v_x = {v_x:5.2f} m/s   p_x = {p_x:7.2f} m   min margin = {worst:6.2f}   driver: {driver}"
        header += "".join(f"   {e.name}: {'green' if o[e.index] >= 0.5 else 'red'}" for e in lights)
        header += "".join(
            f"   {e.vehicle}: {'merged' if o[e.index] >= 0.5 else 'next lane'}"
            for e in self._lane.events
            if e.kind == "cut_in"
        )
        self._text(surface, header, (6, 4), UNSAFE_COLOR if worst < 0 else TEXT_COLOR)
        if note is not None:
            self._text(surface, note[0], (6, 20), NOTE_COLOR if note[1] else TEXT_COLOR)
        if self._screen is not None:
            self._screen.blit(surface, (0, 0))
            pygame.event.pump()
            pygame.display.flip()
            if self._clock is not None:
                self._clock.tick(self.fps)
            return None
        frame = pygame.surfarray.array3d(surface)  # W x H x 3
        return np.ascontiguousarray(np.transpose(frame, (1, 0, 2)), dtype=np.uint8)

    def _gap_bars(self, surface: Any, o: np.ndarray, positions: np.ndarray, margins: np.ndarray) -> None:
        """A bar for every gap that rows guard: the lane's pairs, and a car that has cut in (below the
        lane, right of the follower's)."""
        lane_y = self._lane_width
        for i, (front, back, gap_row, ttc_row) in enumerate(self._pairs):
            margin = float(min(margins[gap_row], margins[ttc_row]))
            above = self._lane.vehicles[front].role == "human"  # the gap to a car ahead above the lane
            self._stagger = 12 * (i % 2) if len(self._pairs) > 2 else 0  # neighbouring labels apart
            self._gap_bar(
                surface, float(positions[back]), float(positions[front]), (-0.75 if above else 0.75) * lane_y, margin
            )
        order = list(self._lane.vehicles)
        for e in self._lane.events:
            if e.kind == "cut_in" and o[e.index] >= 0.5:
                back, front = (order.index(self._lane.vehicle(n)) for n in (e.vehicles[0], e.vehicle))
                margin = float(min(margins[r] for r in e.rows))
                self._gap_bar(surface, float(positions[back]), float(positions[front]), 0.75 * self._lane_width, margin)

    def _draw_light(self, surface: Any, position: float = 0.0, green: bool = False) -> None:
        pygame = self._pygame
        half = 0.5 * self._lane_width
        top, bottom = surface.pos2pix(position, -half), surface.pos2pix(position, half)
        pygame.draw.line(surface, (255, 255, 255), top, bottom, max(2, surface.pix(0.4)))
        cx, cy = surface.pos2pix(position, -half - 1.5)
        pygame.draw.circle(surface, (0, 200, 0) if green else (220, 0, 0), (cx, cy), max(3, surface.pix(0.9)))

    def _gap_bar(self, surface: Any, rear: float, front: float, y: float, margin: float) -> None:
        """A bar between two cars at lateral offset ``y`` [m], labelled with the gap and the margin."""
        pygame = self._pygame
        color = SAFE_COLOR if margin >= 0 else UNSAFE_COLOR
        start, end = surface.pos2pix(rear, y), surface.pos2pix(front, y)
        pygame.draw.line(surface, color, start, end, 3)
        for point in (start, end):
            pygame.draw.line(surface, color, (point[0], point[1] - 4), (point[0], point[1] + 4), 2)
        gap = front - rear
        label = f"{gap:.1f} m (margin {margin:+.1f})" if len(self._pairs) <= 2 else f"{gap:.1f} m ({margin:+.1f})"
        offset = (-16 - self._stagger) if y < 0 else (6 + self._stagger)
        mid = ((start[0] + end[0]) // 2 - (40 if len(self._pairs) <= 2 else 28), start[1] + offset)
        self._text(surface, label, mid, color)

    def _text(self, surface: Any, text: str, position: tuple[int, int], color: tuple[int, int, int]) -> None:
        surface.blit(self._font.render(text, True, color), position)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None
