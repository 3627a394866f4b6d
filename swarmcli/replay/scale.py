"""Large-swarm logs (schemas/log-v1.md, "Large swarms"): subsample, complete counts, density grid.

Above a threshold of chains a log keeps the positions and statuses of a fixed, seeded random
subsample (``/sample`` holds their indices), every chain's exit (``/exits``, as always), the
per-frame counts of every status (``/frames/counts``) and a per-frame 2-D histogram of the
active chains over the network's bounds (``/frames/density``). Pure numpy: the writer, the
reader, ``swarm check``, the view and the report share these helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmcli.replay import format as fmt
from swarmcli.replay import trials

DEFAULT_THRESHOLD = 20_000  # chains: a larger swarm is logged subsampled (unless --log-full)
DEFAULT_SAMPLE = 2_000  # chains whose positions are kept
DEFAULT_BIN_UM = 100  # density bin (square), um: 10 bins across a 1 mm vessel
SAMPLE_STREAM = 0x5A4D  # the sample's random stream: (seed, this), apart from the start's
COUNTS_DTYPE = "int32"
NAMES = ("counts", "density")  # the extension's frame datasets


@dataclass(frozen=True)
class DensityGrid:
    """Square bins of ``bin_um`` from ``origin_um`` (the lower-left corner of bin [0, 0]):
    bin [iy, ix] holds x in [x0 + ix b, x0 + (ix + 1) b), y likewise; shape (ny, nx)."""

    origin_um: tuple[int, int]
    bin_um: int
    shape: tuple[int, int]  # (ny, nx)

    @classmethod
    def over(cls, bounds_m: tuple[float, float, float, float], bin_um: int = DEFAULT_BIN_UM
             ) -> DensityGrid:
        """The grid covering bounds (minx, miny, maxx, maxy), m, on multiples of the bin."""
        if not (isinstance(bin_um, int) and 1 <= bin_um <= 10_000):
            raise ValueError(f"density bin {bin_um!r} um is not a whole number in 1..10000")
        lo = [math.floor(v / fmt.POSITION_SCALE_M / bin_um) for v in bounds_m[:2]]
        hi = [math.ceil(v / fmt.POSITION_SCALE_M / bin_um) for v in bounds_m[2:]]
        nx, ny = (max(h - low, 1) for h, low in zip(hi, lo, strict=True))
        return cls((lo[0] * bin_um, lo[1] * bin_um), int(bin_um), (ny, nx))

    def histogram(self, positions_m: np.ndarray, status: np.ndarray, dtype=np.uint32
                  ) -> np.ndarray:
        """Counts (ny, nx) of the active chains (status 0) in each bin; chains off the grid
        go to its edge bins. A few passes over the arrays, no compaction."""
        ny, nx = self.shape
        inv = 1.0 / (self.bin_um * fmt.POSITION_SCALE_M)
        pos = np.asarray(positions_m)
        fx = pos[:, 0] * inv - self.origin_um[0] / self.bin_um
        fy = pos[:, 1] * inv - self.origin_um[1] / self.bin_um
        np.clip(fx, 0, nx - 1, out=fx)
        np.clip(fy, 0, ny - 1, out=fy)
        flat = fy.astype(np.intp)
        flat *= nx
        flat += fx.astype(np.intp)
        flat[np.asarray(status) != fmt.ACTIVE] = ny * nx  # one extra bin for the rest
        counts = np.bincount(flat, minlength=ny * nx + 1)[:ny * nx]
        return counts.astype(dtype, copy=False).reshape(ny, nx)

    def centres_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Bin centres: x (nx,) and y (ny,), m."""
        ny, nx = self.shape
        b = self.bin_um
        return ((self.origin_um[0] + (np.arange(nx) + 0.5) * b) * fmt.POSITION_SCALE_M,
                (self.origin_um[1] + (np.arange(ny) + 0.5) * b) * fmt.POSITION_SCALE_M)


def density_dtype(particles: int) -> str:
    """uint16 while a bin cannot overflow (N <= 65535), else uint32."""
    return "uint16" if particles <= np.iinfo(np.uint16).max else "uint32"


@dataclass(frozen=True)
class Plan:
    """How a large swarm is logged: the sampled chains (sorted indices) and the grid."""

    sample: np.ndarray  # (K,) int32, sorted, unique
    grid: DensityGrid
    seed: int = 0

    @property
    def size(self) -> int:
        return len(self.sample)


def choose_sample(particles: int, size: int, seed: int) -> np.ndarray:
    """K distinct chains of N, the same for the same (N, K, seed), sorted."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, SAMPLE_STREAM])
    return np.sort(rng.choice(particles, size=size, replace=False)).astype(np.int32)


def plan(particles: int, bounds_m, seed: int, *, sample: int = DEFAULT_SAMPLE,
         threshold: int = DEFAULT_THRESHOLD, full: bool = False,
         bin_um: int = DEFAULT_BIN_UM) -> Plan | None:
    """The plan for a log of N chains: None (full positions) at or below the threshold, with
    ``full``, or when the sample would hold every chain."""
    if sample < 1:
        raise ValueError(f"log sample {sample!r} is not a positive number of chains")
    if threshold < 0:
        raise ValueError(f"log threshold {threshold!r} is negative")
    if full or particles <= threshold or sample >= particles:
        return None
    return Plan(choose_sample(particles, sample, seed), DensityGrid.over(bounds_m, bin_um),
                int(seed))


def frame_fields(plan: Plan, codes: int, particles: int) -> tuple[fmt.FrameField, ...]:
    """The extension's frame datasets (codes: statuses 2 + outlets), before /frames/time."""
    g = plan.grid
    return (fmt.FrameField("counts", COUNTS_DTYPE, (codes,), "", -1,
                           "every chain's status counts: active, inlet, outlet j"),
            fmt.FrameField("density", density_dtype(particles), g.shape, "chains", 0,
                           "active chains per bin (y, x) of bin_um from origin_um"))


def write_layout(f, datasets: dict, plan: Plan, outlets) -> None:
    """Create /sample and label the extension's datasets (h5py objects, given)."""
    ds = f.create_dataset("sample", data=plan.sample, dtype="int32")
    ds.attrs["units"], ds.attrs["seed"] = "", int(plan.seed)
    ds.attrs["description"] = ("indices of the chains whose positions and statuses "
                               "/frames/positions and /frames/status hold, in this order")
    datasets["counts"].attrs["labels"] = fmt.status_labels(outlets)
    dens = datasets["density"]
    dens.attrs["bin_um"] = int(plan.grid.bin_um)
    dens.attrs["origin_um"] = np.asarray(plan.grid.origin_um, dtype=np.int64)


def grid_of(ds) -> DensityGrid:
    """The grid of a stored /frames/density dataset, from its attributes."""
    origin = tuple(int(v) for v in np.asarray(ds.attrs["origin_um"]))
    return DensityGrid((origin[0], origin[1]), int(ds.attrs["bin_um"]), tuple(ds.shape[1:]))


def sample_rows(rows: np.ndarray, sample: np.ndarray) -> np.ndarray:
    """The exits rows of the sampled chains, with ``particle`` renumbered to the chain's
    column in the sample (as /frames/status holds them)."""
    col = np.searchsorted(sample, rows["particle"]).clip(0, max(len(sample) - 1, 0))
    keep = (sample[col] == rows["particle"]) if len(sample) else np.zeros(len(rows), bool)
    out = rows[keep].copy()
    out["particle"] = col[keep]
    return out


def exit_codes(rows: np.ndarray) -> np.ndarray:
    """The status code of each exits row: 1 the inlet, 2 + j outlet j."""
    return np.where(rows["outlet"] == fmt.EXIT_INLET, fmt.INLET,
                    rows["outlet"].astype(np.int64) + fmt.FIRST_OUTLET)


def counts_from_exits(times: np.ndarray, numbers: np.ndarray, rows: np.ndarray,
                      codes: int, particles: int) -> np.ndarray:
    """Per-frame counts (F, codes) of every status that the exits table implies: a chain
    counts for its outlet from the frame it left in until its trial's last frame."""
    f = len(times)
    out = np.zeros((f, codes), dtype=np.int64)
    if f == 0:
        return out
    k = trials.exit_frames(times, rows["time"])
    np.add.at(out, (k, exit_codes(rows).clip(0, codes - 1)), 1)
    for s in trials.runs(numbers, times):  # cumulative within each trial
        out[s.first_frame:s.end] = np.cumsum(out[s.first_frame:s.end], axis=0)
    out[:, fmt.ACTIVE] = particles - out[:, 1:].sum(axis=1)
    return out


def status_at(rows: np.ndarray, row_frames: np.ndarray, first: int, frame: int,
              particles: int) -> np.ndarray:
    """Every chain's status at ``frame`` of the trial starting at frame ``first``, from the
    exits table (rows, and the frame each occurred in)."""
    status = np.zeros(particles, dtype=np.int16)
    mine = (row_frames >= first) & (row_frames <= frame)
    r = rows[mine]
    ok = (r["particle"] >= 0) & (r["particle"] < particles)
    status[r["particle"][ok]] = exit_codes(r[ok])
    return status


def check(log) -> list[str]:
    """``swarm check`` on the extension of a LogReader's file: types and shapes, the sample's
    indices, counts that sum to N and agree with the exits, densities that sum to the active
    counts. [] for a log without the extension."""
    h5, out = log.h5, []
    if "sample" not in h5:
        extra = [k for k in NAMES if f"frames/{k}" in h5]
        return [f"/frames/{k} without /sample" for k in extra]
    n, codes = log.particles, fmt.FIRST_OUTLET + len(log.outlets)
    sample = log.sample
    if sample is None:
        return ["/sample is not a 1-D integer dataset"]
    if len(sample) == 0 or len(sample) >= n or np.any(np.diff(sample) <= 0) or (
            sample[0] < 0 or sample[-1] >= n):
        out.append(f"/sample: {len(sample)} indices that are not sorted, distinct chains in "
                   f"0..{n - 1} (fewer than N)")
    missing = [k for k in NAMES if f"frames/{k}" not in h5]
    if missing:
        return out + [f"/frames/{k} missing (a log with /sample has it)" for k in missing]
    cds, dds = h5["frames/counts"], h5["frames/density"]
    if cds.dtype != np.dtype(COUNTS_DTYPE) or cds.shape[1:] != (codes,):
        out.append(f"/frames/counts is {cds.dtype} {cds.shape[1:]} per frame, not "
                   f"{COUNTS_DTYPE} ({codes},)")
    if dds.dtype not in (np.dtype("uint16"), np.dtype("uint32")) or dds.ndim != 3:
        out.append(f"/frames/density is {dds.dtype} with {dds.ndim} axes, not uint16 or "
                   "uint32 (frames, ny, nx)")
    for ds in (cds, dds):
        if ds.chunks is None or ds.maxshape[0] is not None:
            out.append(f"{ds.name} is not chunked and unlimited along time")
    try:
        grid = grid_of(dds)
        if grid.bin_um < 1:
            raise ValueError
    except (KeyError, ValueError, TypeError):
        out.append("/frames/density has no bin_um (a positive integer) and origin_um (2 "
                   "integers)")
    if out:
        return out
    f = log.frames
    counts = cds[:f].astype(np.int64)
    bad_sum = np.count_nonzero(counts.sum(axis=1) != n)
    if bad_sum:
        out.append(f"/frames/counts: {bad_sum} frames whose counts do not sum to {n}")
    try:
        want = counts_from_exits(log.times, log.trial_numbers, log.exits(), codes, n)
        wrong = np.flatnonzero((counts != want).any(axis=1))
        if wrong.size:
            out.append(f"/frames/counts: {wrong.size} frames disagree with /exits (first: "
                       f"frame {int(wrong[0])})")
    except Exception as e:  # noqa: BLE001 - a damaged table is reported by the exits check
        out.append(f"/frames/counts: cannot be compared with /exits ({type(e).__name__})")
    step = (dds.chunks or (fmt.CHUNK_FRAMES,))[0]
    bad = []
    for i in range(0, f, step):
        total = dds[i:min(f, i + step)].sum(axis=(1, 2), dtype=np.int64)
        bad.extend(np.flatnonzero(total != counts[i:i + len(total), fmt.ACTIVE]) + i)
    if bad:
        out.append(f"/frames/density: {len(bad)} frames whose total is not the active count "
                   f"(first: frame {int(bad[0])})")
    return out
