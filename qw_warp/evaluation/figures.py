"""The evaluation report's figures (PNG, written atomically): the paper's Figs. 4-6 from the recorded
walks, the K sweep and the heat map from the results, and one re-contact seen up close."""

from __future__ import annotations

import io
import pathlib
from typing import Any

import numpy as np

from qw_warp.evaluation.report import HEATMAP_SPEEDS, impact_velocity
from qw_warp.files import write_atomically


def save_figure(fig: Any, path: pathlib.Path) -> None:
    """A matplotlib figure as PNG, written atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    write_atomically(path, buffer.getvalue())


def write_figures(
    results: dict[str, Any], figures: dict[str, Any], out: pathlib.Path, warmup_s: float
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = 3.0
    recordings = figures["recordings"]
    for filename, title, ylabel, series in (
        (
            "fig4_left_foot_velocity.png",
            "Left foot vertical velocity (mean of the 4 corners), swing shaded",
            "v_z (m/s)",
            lambda r, w: r.corner_vel[:, w, 0, :, 2].mean(-1),
        ),
        (
            "fig5_tracking.png",
            "Forward velocity tracking (episode 0)",
            "v_x (m/s)",
            lambda r, w: r.base_lin_vel[:, w, 0],
        ),
        (
            "fig6_right_foot_force.png",
            "Right foot normal contact force (episode 0, last substep of each step)",
            "force (N)",
            lambda r, w: r.foot_force[:, w, 1],
        ),
    ):
        fig, axes = plt.subplots(
            len(recordings), 1, figsize=(8, 2.0 * len(recordings)), sharex=True, squeeze=False
        )
        for ax, (name, (r, index)) in zip(axes[:, 0], recordings.items(), strict=True):
            w = r.worlds(index)[0]
            start = int(round(warmup_s / r.control_dt))
            stop = min(len(r.done), start + int(round(window / r.control_dt)))
            t = np.arange(stop - start) * r.control_dt
            ax.plot(t, series(r, w)[start:stop], lw=1.0)
            if filename.startswith("fig4"):
                swing = r.foot_contact[start:stop, w, 0] < 0.5
                ax.fill_between(
                    t, 0, 1, where=swing, color="0.85", transform=ax.get_xaxis_transform(), step="mid"
                )
            if filename.startswith("fig5"):
                ax.axhline(0.4, color="k", ls="--", lw=0.8)
            if filename.startswith("fig6"):
                ax.axhline(330.0, color="r", ls=":", lw=0.8)
            ax.set_ylabel(ylabel)
            ax.set_title(name, fontsize=9)
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        save_figure(fig, out / filename)
        plt.close(fig)
    if results.get("k_sweep"):
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        for label, sweep in results["k_sweep"].items():
            ks = [float(k) for k in sweep]
            mean = [s["impact_velocity"]["mean"] for s in sweep.values()]
            ci = [s["impact_velocity"]["ci95"] for s in sweep.values()]
            ax.errorbar(ks, mean, yerr=ci, marker="o", capsize=3, label=label)
        for name, s in results["main"].items():
            if name.startswith("baseline"):
                ax.axhline(impact_velocity(s), ls="--", color="r", lw=0.8, label=name)
        ax.set_xlabel("K")
        ax.set_ylabel("impact velocity (m/s)")
        ax.set_title("Quietness command sweep at 0.4 m/s (every impact, 95 % CI)", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, out / "k_sweep.png")
        plt.close(fig)
    if figures["heat"]:
        labels = [label for label in figures["heat"] if len(next(iter(figures["heat"][label].values()))) > 1]
        if labels:
            fig, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.4), squeeze=False)
            for ax, label in zip(axes[0], labels, strict=True):
                heat = figures["heat"][label]
                speeds = [vx for vx in heat if float(vx) in HEATMAP_SPEEDS]
                ks = sorted(heat[speeds[0]], key=float)
                grid = np.array([[heat[vx][k] for k in ks] for vx in speeds])
                image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(len(ks)), ks)
                ax.set_yticks(range(len(speeds)), speeds)
                ax.set_xlabel("K")
                ax.set_ylabel("commanded vx (m/s)")
                ax.set_title(f"{label}: impact velocity (m/s)", fontsize=9)
                for i in range(grid.shape[0]):
                    for j in range(grid.shape[1]):
                        ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7, color="w")
                fig.colorbar(image, ax=ax)
            fig.tight_layout()
            save_figure(fig, out / "heatmap.png")
            plt.close(fig)
    series = figures["series"].get("baseline")
    if series is not None and len(series["time"]):
        recontact_figure(series, out, warmup_s, plt)


def recontact_figure(series: dict[str, np.ndarray], out: pathlib.Path, warmup_s: float, plt: Any) -> None:
    """One stance of the baseline's left foot in C MuJoCo at the physics rate: sole force and fastest
    corner speed, with its impact events marked (green: the touchdown after the swing; red: a
    re-contact, an onset after less than 10 ms without contact)."""
    t, force, speed = series["time"], series["force"][:, 0], series["speed"][:, 0]
    dt = t[1] - t[0]
    contact = force > 1.0
    onsets = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    short = int(round(0.01 / dt))
    recontact = np.array([contact[max(0, i - short) : i].any() for i in onsets], bool)
    after = (t[onsets] > warmup_s) & recontact
    if not after.any():
        return
    chosen = onsets[after][0]
    start = max(0, chosen - int(round(0.45 / dt)))
    stop = min(len(t), chosen + int(round(0.25 / dt)))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 4), sharex=True)
    top.plot(t[start:stop], force[start:stop], lw=1.0)
    top.set_ylabel("left sole force (N)")
    bottom.plot(t[start:stop], speed[start:stop], lw=1.0, color="C1")
    bottom.set_ylabel("fastest corner down (m/s)")
    for onset, again in zip(onsets, recontact, strict=True):
        if start <= onset < stop:
            for ax in (top, bottom):
                ax.axvline(t[onset], color="r" if again else "g", ls=":", lw=1.0)
    bottom.set_xlabel("time (s)")
    top.set_title(
        f"Baseline, left foot in C MuJoCo at {1 / dt:.0f} Hz: touchdown (green) and re-contact (red)",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, out / "recontact.png")
    plt.close(fig)
