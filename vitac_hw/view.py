"""Live heat maps of one or more pads with matplotlib: the operator's feedback screen.

Drawing uses blitting (only the images are redrawn), which keeps a 16x16 pad well above
30 FPS; the title of each pad shows the rate frames arrive at.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vitac_hw import protocol as P
from vitac_hw.io.stream import MultiStream


class HeatmapView:
    """One image per pad, refreshed from a MultiStream with the newest frame of each pad."""

    def __init__(self, infos: list[P.Info | None], names: list[str], vmax: int = 1023,
                 interactive: bool = True) -> None:
        import matplotlib

        if not interactive:
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self._plt = plt
        n = len(names)
        self.fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.8), squeeze=False)
        self.axes = axes[0]
        self.images = []
        self.titles = []
        for ax, info, name in zip(self.axes, infos, names, strict=True):
            rows, cols = (info.rows, info.cols) if info else (16, 16)
            im = ax.imshow(np.zeros((rows, cols)), vmin=0, vmax=vmax, cmap="inferno", interpolation="nearest",
                           animated=interactive)
            ax.set_xlabel("sense line (mux channel)")
            ax.set_ylabel("driven line (74HC595 output)")
            label = info.pad_id if info and info.pad_id else name
            self.titles.append(ax.set_title(label, fontsize=9))
            self.images.append(im)
        self.fig.colorbar(self.images[-1], ax=list(self.axes), shrink=0.8, label="ADC counts")
        self.interactive = interactive

    def run(self, multi: MultiStream, seconds: float | None, save: Path | None) -> dict:
        """Show frames until ``seconds`` pass (or the window closes); optionally save the last view."""
        latest: dict[int, np.ndarray] = {}
        arrived = [0] * len(self.images)
        shown = 0
        t0 = time.monotonic()
        render_time = 0.0
        if self.interactive:
            self._plt.show(block=False)
        while seconds is None or time.monotonic() - t0 < seconds:
            for tf in _drain(multi):
                latest[tf.stream] = tf.samples
                arrived[tf.stream] += 1
            if self.interactive and not self._plt.fignum_exists(self.fig.number):
                break
            r0 = time.perf_counter()
            elapsed = max(time.monotonic() - t0, 1e-6)
            for i, im in enumerate(self.images):
                if i in latest:
                    im.set_data(latest[i])
                self.titles[i].set_text(f"{self.titles[i].get_text().split(' ')[0]}  {arrived[i] / elapsed:.0f} FPS")
            self.fig.canvas.draw_idle() if self.interactive else self.fig.canvas.draw()
            self.fig.canvas.flush_events()
            render_time += time.perf_counter() - r0
            shown += 1
            if self.interactive:
                self._plt.pause(0.001)
            else:
                time.sleep(1 / 60)
        if save is not None:
            self.fig.savefig(save, dpi=110)
        self._plt.close(self.fig)
        return {"frames_shown": shown, "render_fps": shown / render_time if render_time else 0.0,
                "frames_received": arrived, "saved": str(save) if save else None}


def _drain(multi: MultiStream) -> list:
    out = []
    for s in multi.streams:
        while not s.queue.empty():
            out.append(s.queue.get_nowait())
    return out
