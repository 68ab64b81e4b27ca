"""Figures and animations of recorded episodes (matplotlib, imported only when used).

``plot_trajectories`` draws the 3D paths of the HOV, the escorts and the planned waypoint
with the obstacles; ``plot_performance`` the four panels of the paper's Fig. 6 (edge errors
e_ij(t), control inputs τ̄, the HOV's tracking error e_t, the HOV's parameter estimates ϕ̂);
``animate`` writes a GIF. Every function takes the (T, B, ...) arrays of
``History.arrays()`` (what ``run_scenario`` returns) and one scene index, and closes its figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.physics.obstacles import CYLINDER, ObstacleField
from ..core.rules.predicates import edge_deviation, tracking_error

Array = np.ndarray

__all__ = ["plot_trajectories", "plot_performance", "animate", "SceneRenderer"]


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - exercised without the extra
        raise ImportError("rendering needs matplotlib: pip install 'escort-env[render]'") from err
    return plt


def _draw_obstacles(ax, obstacles: ObstacleField | None, scene: int, t: float = 0.0) -> None:
    if obstacles is None or obstacles.num_slots == 0:
        return
    centers = obstacles.centers(np.full(obstacles.num_scenes, t))[scene]
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    for k in np.flatnonzero(obstacles.active[scene]):
        c, r = centers[k], obstacles.radius[scene, k]
        if obstacles.kind[scene, k] == CYLINDER:
            h = min(obstacles.half_height[scene, k], 30.0)
            th, z = np.mgrid[0 : 2 * np.pi : 24j, -1:1:2j]
            ax.plot_surface(
                c[0] + r * np.cos(th), c[1] + r * np.sin(th), c[2] + h * z, color="0.5", alpha=0.35, linewidth=0
            )
        else:
            ax.plot_surface(
                c[0] + r * np.cos(u) * np.sin(v),
                c[1] + r * np.sin(u) * np.sin(v),
                c[2] + r * np.cos(v),
                color="0.5",
                alpha=0.35,
                linewidth=0,
            )


def plot_trajectories(
    arrays: dict[str, Array], path: str | Path, scene: int = 0, obstacles: ObstacleField | None = None, title: str = ""
) -> Path:
    """3D paths of every vehicle and the waypoint; formation snapshots every quarter."""
    plt = _pyplot()
    p = arrays["hand_position"][:, scene]  # (T, n, 3)
    fig = plt.figure(figsize=(7, 6))
    try:
        ax = fig.add_subplot(projection="3d")
        _draw_obstacles(ax, obstacles, scene)
        n = p.shape[1]
        for i in range(n - 1):
            ax.plot(*p[:, i].T, lw=0.8, color="tab:blue", alpha=0.7, label="escorts" if i == 0 else None)
        ax.plot(*p[:, -1].T, lw=2.0, color="tab:red", label="HOV")
        ax.plot(*arrays["waypoint"][:, scene].T, lw=1.0, ls="--", color="k", label="waypoint")
        for k in np.linspace(0, len(p) - 1, 5).astype(int):
            ax.scatter(*p[k, :-1].T, s=10, color="tab:blue")
            ax.scatter(*p[k, -1], s=25, color="tab:red", marker="^")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend(loc="upper left")
        ax.set_title(title or "trajectories")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def _time_axis(ax, t: Array) -> None:
    """Seconds on a symmetric-log axis, linear over the first 10 s: the transient (formation
    convergence) and the whole episode on one axis."""
    end = float(t[-1]) if t.size else 1.0
    if end > 20.0:
        ax.set_xscale("symlog", linthresh=10.0, linscale=1.0)
        ticks = [x for x in (0, 2, 4, 6, 8, 10, 20, 50, 100, 200, 500, 1000, 2000) if x <= end]
        ax.set_xticks(ticks, [str(x) for x in ticks])
    ax.set_xlim(0.0, end)
    ax.set_xlabel("t [s] (linear to 10 s, logarithmic beyond)" if t.size and t[-1] > 20.0 else "t [s]")


def plot_performance(arrays: dict[str, Array], edges: Array, path: str | Path, scene: int = 0, title: str = "") -> Path:
    """The paper's Fig. 6: (a) e_ij(t), (b) τ̄_i(t), (c) e_t(t), (d) ϕ̂ of the last controlled
    vehicle (if recorded), each with its units and a legend."""
    plt = _pyplot()
    t = arrays["time"][:, scene]
    p = arrays["hand_position"][:, scene]
    err = edge_deviation(p, arrays["distance"][:, scene], edges)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5))
    try:
        ax = axes[0, 0]
        ax.plot(t, err, lw=0.7)
        ax.axhline(0.1, color="k", ls=":", lw=0.8, label="±0.1 m (converged)")
        ax.axhline(-0.1, color="k", ls=":", lw=0.8)
        ax.set_ylim(max(err.min(), -2.0), min(err.max(), 2.0))
        ax.set_ylabel(r"$\|p_i - p_j\| - d_{ij}$ [m]")
        ax.set_title(f"(a) edge errors $e_{{ij}}$, {err.shape[1]} edges")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[0, 1]
        tau = arrays["applied_input"][:, scene]
        ax.plot(t, tau[:, :, 0], lw=0.6, color="tab:blue")
        ax.set_ylabel("surge force [N]", color="tab:blue")
        torque = ax.twinx()
        torque.plot(t, tau[:, :, 1], lw=0.6, ls="--", color="tab:orange")
        torque.plot(t, tau[:, :, 2], lw=0.6, ls=":", color="tab:green")
        torque.set_ylabel("torque [N·m]")
        handles = [
            plt.Line2D([], [], color="tab:blue", label="surge [N] (left)"),
            plt.Line2D([], [], color="tab:orange", ls="--", label="pitch [N·m] (right)"),
            plt.Line2D([], [], color="tab:green", ls=":", label="yaw [N·m] (right)"),
        ]
        ax.legend(handles=handles, loc="upper right", fontsize=8)
        ax.set_title(r"(b) applied inputs $\bar\tau_i$, every vehicle")
        ax = axes[1, 0]
        ax.plot(t, tracking_error(arrays["waypoint"][:, scene], p[:, -1]), color="tab:red", label=r"$\|e_t\|$")
        ax.set_ylabel("distance to the waypoint [m]")
        ax.set_title(r"(c) HOV tracking error $\|e_t\| = \|p_t - p_n\|$")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, 1]
        if "phi_hat" in arrays:
            phi = arrays["phi_hat"][:, scene, -1]
            for k in range(phi.shape[-1]):
                ax.plot(t, phi[:, k], lw=0.8, label=rf"$\hat\phi_{{{k + 1}}}$")
            ax.set_ylabel("estimate [units of each ϕ entry]")
            ax.set_title(r"(d) parameter estimates $\hat\phi$ of the last controlled vehicle")
            ax.legend(loc="upper left", fontsize=7, ncol=4)
        else:
            ax.set_axis_off()
        for a in axes.ravel():
            if a.axison:
                _time_axis(a, t)
                a.grid(alpha=0.3)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def animate(
    arrays: dict[str, Array],
    edges: Array,
    path: str | Path,
    scene: int = 0,
    obstacles: ObstacleField | None = None,
    frames: int = 80,
    fps: int = 10,
) -> Path:
    """A GIF of the formation (edges drawn) moving along its path."""
    plt = _pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    p = arrays["hand_position"][:, scene]
    times = arrays["time"][:, scene]
    e = np.asarray(edges)
    idx = np.linspace(0, len(p) - 1, frames).astype(int)
    lo, hi = p.reshape(-1, 3).min(axis=0) - 2, p.reshape(-1, 3).max(axis=0) + 2
    fig = plt.figure(figsize=(5.5, 5))
    try:
        ax = fig.add_subplot(projection="3d")

        def draw(k: int) -> Sequence:
            ax.cla()
            _draw_obstacles(ax, obstacles, scene, float(times[k]))
            ax.plot(*p[: k + 1, -1].T, color="tab:red", lw=1.5)
            for a, b in e:
                ax.plot(*np.stack((p[k, a], p[k, b])).T, color="tab:blue", lw=0.6)
            ax.scatter(*p[k, :-1].T, s=12, color="tab:blue")
            ax.scatter(*p[k, -1], s=30, color="tab:red", marker="^")
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_zlabel("z [m]")
            ax.set_title(f"t = {times[k]:.1f} s — HOV (red, its path) and escorts (blue, rigid graph)", fontsize=9)
            return []

        anim = FuncAnimation(fig, draw, frames=idx, blit=False)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        anim.save(path, writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path


class SceneRenderer:
    """One persistent 3D figure for an environment's ``render()``; ``close()`` may be called twice.

    ``draw`` returns an (H, W, 3) uint8 frame (``rgb_array``) or shows the figure (``human``).
    The artists are made once and only their data change per frame (as matplotlib's animation
    does): clearing and redrawing the axes cost ~85 ms a frame, updating them a fraction.
    Static obstacles are drawn once; moving ones are redrawn.
    """

    def __init__(
        self, edges: Array, human: bool = False, size: tuple[float, float] = (5.0, 5.0), dpi: int = 80
    ) -> None:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        self._plt = _pyplot()
        self.edges = np.asarray(edges)
        self.human = human
        if human:
            self._plt.ion()
        self.fig = self._plt.figure(figsize=size, dpi=dpi)
        self.ax = self.fig.add_subplot(projection="3d")
        self.ax.locator_params(nbins=4)  # tick labels are most of a 3D frame's drawing time
        self._links = Line3DCollection(np.zeros((len(self.edges), 2, 3)), colors="tab:blue", linewidths=0.6)
        self.ax.add_collection3d(self._links)
        self._escorts = self.ax.scatter([], [], [], s=12, color="tab:blue")
        self._hov = self.ax.scatter([], [], [], s=30, color="tab:red", marker="^")
        self._waypoint = self.ax.scatter([], [], [], s=15, color="k", marker="x")
        self._obstacle_artists: list = []
        self._obstacles_static: ObstacleField | None = None

    def _update_obstacles(self, obstacles: ObstacleField | None, time: float) -> None:
        if obstacles is None or obstacles.num_slots == 0:
            return
        static = obstacles.speed_bound()[0] == 0.0
        if static and self._obstacles_static is obstacles:  # the same static field: already drawn
            return
        for artist in self._obstacle_artists:
            artist.remove()
        before = set(self.ax.collections)
        _draw_obstacles(self.ax, obstacles, 0, time)
        self._obstacle_artists = [c for c in self.ax.collections if c not in before]
        self._obstacles_static = obstacles if static else None

    def draw(self, hand_position: Array, waypoint: Array, obstacles: ObstacleField | None, time: float):
        if self.fig is None:
            raise ValueError("the renderer was closed")
        ax, p = self.ax, np.asarray(hand_position, dtype=float)
        self._update_obstacles(obstacles, float(time))
        self._links.set_segments(np.stack((p[self.edges[:, 0]], p[self.edges[:, 1]]), axis=1))
        self._escorts._offsets3d = tuple(p[:-1].T)
        self._hov._offsets3d = tuple(p[-1:].T)
        self._waypoint._offsets3d = tuple(np.asarray(waypoint, dtype=float)[None].T)
        centre, span = p.mean(axis=0), max(float(np.ptp(p, axis=0).max()), 5.0)
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - span, c + span)
        ax.set_title(f"t = {time:.2f} s")
        self.fig.canvas.draw()
        if self.human:
            self._plt.pause(0.001)
            return None
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        return np.array(frame, dtype=np.uint8, copy=True)

    def close(self) -> None:
        if self.fig is not None:
            self._plt.close(self.fig)
            self.fig = None
