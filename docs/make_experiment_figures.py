"""Make the README's Experiments figures from videos the tests render (tests/experiment/render.py):

- ``docs/track-mask.png``: a filmed trial in a registered tree5, its last frame and the
  frame's binarised mask (``swarm track --save-masks``), with the vessels and the outlet end
  regions drawn through the registration and each outlet's tracked share;
- ``docs/fig6-tracked.png``: Figure 6 from tracked videos, the two commands of the README
  (``swarm track tests.csv -o DIR`` and ``swarm validate --experiments DIR --fit ...``) on a
  rendered batch (3 mT; 200, 400 and 800 mT/m; two repeats each, moving at the model's speed
  for a chain length of 6000, within +-5 %).

    python docs/make_experiment_figures.py   # about a minute
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.experiment.render, as the README's demo uses it

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmcli.cli.app import main  # noqa: E402
from swarmcli.core.model.params import Params  # noqa: E402
from swarmcli.core.network.vessels import load_network  # noqa: E402
from swarmcli.experiment.regions import end_regions  # noqa: E402
from swarmcli.replay.experiment import read_experiment  # noqa: E402
from swarmcli.report.fig6 import formula_time, point_params  # noqa: E402
from tests.experiment.render import (  # noqa: E402
    NetworkScene,
    Scene,
    render,
    render_network,
    write_mp4,
)

MASK_OUT = Path(__file__).with_name("track-mask.png")
FIG6_OUT = Path(__file__).with_name("fig6-tracked.png")


def swarm(*args: str) -> str:
    """Run one swarm command line in this process; its stdout."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            main(list(args))
        except SystemExit as e:
            if e.code:
                raise RuntimeError(f"swarm {' '.join(args)}: exit {e.code}") from None
    return buf.getvalue()


def mask_figure(work: Path) -> None:
    scene = NetworkScene()
    frames, _ = render_network(scene)
    video = write_mp4(frames, scene.fps, work / "tree5-trial.mp4")
    log = work / "tree5-trial.h5"
    info = json.loads(swarm("track", str(video), "-o", str(log), "--register", scene.register(),
                            "--network", "tree5", "--save-masks", "--json"))
    exp = read_experiment(log, masks=True)
    mask = exp.frames["masks"][-1]
    net = load_network("tree5")
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 4.3), dpi=90)
    axes[0].imshow(frames[-1], cmap="gray", vmin=0, vmax=255)
    axes[0].set_title(f"last frame ({len(frames)} frames, H.264)", fontsize=9)
    axes[1].imshow(1 - mask, cmap="gray", vmin=0, vmax=1)
    axes[1].set_title("its binarised mask, vessels and outlet end regions", fontsize=9)

    def outline(ax, geom, **kw):
        for poly in getattr(geom, "geoms", [geom]):
            x, y = np.asarray(poly.exterior.coords).T * 1e3
            col, row = scene.to_px(x, y)
            ax.plot(col - 0.5, row - 0.5, **kw)  # imshow puts pixel centres at integers

    outline(axes[1], net.polygon, color="tab:blue", lw=0.7)
    shares = info["shares"]
    for name, geom in zip(net.outlets, end_regions(net), strict=True):
        outline(axes[1], geom, color="tab:orange", lw=0.9)
        cap = net.caps[1 + net.outlets.index(name)]
        u = np.asarray(cap.outward)
        at = (np.asarray(cap.a) + np.asarray(cap.b)) / 2 * 1e3 + 1.5 * u + 1.2 * np.array(
            [-u[1], u[0]])
        col, row = scene.to_px(*at)
        axes[1].text(col, row, name, fontsize=7, ha="center", va="center",
                     color="tab:red" if name == shares["goal"] else "k")
    vessels = {k: v for k, v in shares["vessels_percent"].items() if v and v >= 1}
    axes[1].text(0.02, 0.02, "outlet end regions: " + ", ".join(
        f"{k} {v:.0f}%" for k, v in shares["outlets_percent"].items()) + "\nvessels: "
        + ", ".join(f"{k} {v:.0f}%" for k, v in vessels.items()), fontsize=6.5,
        transform=axes[1].transAxes, va="bottom")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"swarm track --register ... --network tree5: {info['success_percent']:.1f}% "
                 "of the particles' weight at the goal o4", fontsize=9)
    fig.tight_layout()
    fig.savefig(MASK_OUT)
    plt.close(fig)


def fig6_figure(work: Path) -> str:
    fps, speed_px, chain = 30.0, 2.5, 6000
    lines = ["video,field_mT,gradient_mT_per_m,repeat,mm_per_px"]
    k = 0
    for g in (200.0, 400.0, 800.0):
        speed = 1.0 / formula_time(point_params(Params.from_user({"chain-length": chain}),
                                                3.0, g), g)
        for repeat, factor in ((1, 0.95), (2, 1.05)):
            k += 1
            scene = Scene(width=200, height=160, frames=36, still=6, speed_px=speed_px,
                          start=(50.0, 100.0), particles=120, spread_px=7.0, seed=40 + k)
            write_mp4(render(scene)[0], fps, work / f"test{k}.mp4")
            lines.append(f"test{k}.mp4,3,{g:g},{repeat},{speed * factor / (fps * speed_px):.9g}")
    (work / "tests.csv").write_text("\n".join(lines) + "\n")
    swarm("track", str(work / "tests.csv"), "-o", str(work / "tracked"), "--start", "auto")
    return swarm("validate", "--experiments", str(work / "tracked"), "--fit", "chain-length",
                 "--fields", "3", "--gradients", "200,400,800", "--plot", str(FIG6_OUT),
                 "--force")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        mask_figure(Path(tmp))
        print(fig6_figure(Path(tmp)))
    for out in (MASK_OUT, FIG6_OUT):
        print(f"{out}: {out.stat().st_size / 1e3:.0f} kB")
