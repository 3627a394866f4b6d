"""track.track_frame: one frame measured against a prepared state gives the row that
track.track gives it (track itself measures each frame so); the live camera measures with it,
not with track over a clip."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.device.camera import open_frames
from swarmcli.errors import TrackError
from swarmcli.experiment import scale as scales
from swarmcli.experiment.track import TrackOptions, prepare, track, track_frame
from tests.experiment.render import Scene, render, write_pngs

MM_PER_PX = 0.01


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    scene = Scene(frames=24)
    frames, _ = render(scene)
    folder = tmp_path_factory.mktemp("frame")
    return scene, frames, write_pngs(frames, folder / "frames")


OPTIONS = [TrackOptions(), TrackOptions(save_masks=True, roi=(10, 5, 310, 236)),
           TrackOptions(flat_field=True, threshold=20.0, min_area_px=9, save_masks=True)]


@pytest.mark.parametrize("options", OPTIONS, ids=["default", "roi-masks", "flat-threshold"])
def test_each_frame_measured_alone_is_its_row_of_the_track(filmed, options):
    scene, images, folder = filmed
    scale = scales.plain(MM_PER_PX, scene.height)
    tr = track(open_frames(folder, fps=scene.fps), scale, options)
    state = prepare(open_frames(folder, fps=scene.fps), scale, options)
    assert np.array_equal(state.background, tr.background)
    for k, image in enumerate(images):
        m = track_frame(state, image)
        assert m.detected == tr.detected[k]
        assert m.blobs == tr.blobs[k]
        for got, want in ((m.centroid_mm, tr.centroid_mm[k]), (m.centroid_px, tr.centroid_px[k]),
                          (m.spread_mm, tr.spread_mm[k]), (m.area_mm2, tr.area_mm2[k]),
                          (m.orientation_deg, tr.orientation_deg[k]),
                          (m.threshold, tr.threshold[k]), (m.noise, tr.noise[k])):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, equal_nan=True)
        if options.save_masks:
            assert tr.masks is not None and np.array_equal(m.mask, tr.masks[k])
        else:
            assert m.mask is None
    assert tr.detected.sum() >= 8  # the test measures frames with particles


def test_a_prepared_state_takes_a_given_background_and_refuses_one_of_another_size(filmed):
    scene, images, folder = filmed
    frames = open_frames(folder, fps=scene.fps)
    scale = scales.plain(MM_PER_PX, scene.height)
    first = prepare(frames, scale, TrackOptions(background="first"))
    given = prepare(frames, scale, TrackOptions(), background=images[0])
    assert np.array_equal(first.background, given.background)
    with pytest.raises(TrackError, match="allowed: the video's 320x240"):
        prepare(frames, scale, TrackOptions(), background=images[0][:10])
    with pytest.raises(TrackError, match="--min-area 0"):
        prepare(frames, scale, TrackOptions(min_area_px=0))


def test_the_live_tracker_measures_a_frame_with_track_frame_not_track(filmed, monkeypatch):
    from swarmcli.experiment import live

    scene, images, folder = filmed
    spec = live.CameraSpec(str(folder), TrackOptions(), mm_per_px=MM_PER_PX, fps=scene.fps)
    tracker = live.FrameTracker.of(spec, open_frames(folder, fps=scene.fps))
    tr = track(open_frames(folder, fps=scene.fps), tracker.scale, TrackOptions())

    def no_clip(*a, **k):
        raise AssertionError("the live tracker tracked a clip")

    monkeypatch.setattr(live, "track", no_clip, raising=False)
    seen = np.flatnonzero(tr.detected)
    for k in seen[[0, len(seen) // 2, -1]]:
        rec = tracker.measure(images[k], k, k / scene.fps, with_mask=True, received=k + 1)
        np.testing.assert_allclose(rec.centroid_mm, tr.centroid_mm[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rec.spread_mm, tr.spread_mm[k], rtol=0, atol=1e-12)
        assert rec.blobs == tr.blobs[k] and rec.received == k + 1
        assert rec.mask is not None and rec.mask.shape == (scene.height, scene.width)
    unseen = int(np.flatnonzero(~tr.detected)[0])
    rec = tracker.measure(images[unseen], unseen, 0.0, with_mask=True)
    assert not rec.detected and rec.mask is None and rec.blobs == 0
    blank = tracker.measure(np.asarray(tracker.background), 0, 0.0, with_mask=True)
    assert not blank.detected and blank.mask is None


@pytest.mark.parametrize("options", [TrackOptions(), TrackOptions(dark=False, threshold=3.0),
                                     TrackOptions(roi=(10, 5, 310, 236), save_masks=True),
                                     TrackOptions(threshold=20.0, min_area_px=9)],
                         ids=["default", "bright", "roi-masks", "threshold"])
def test_the_fused_passes_give_the_stored_contrasts_numbers_exactly(filmed, options):
    """An 8-bit frame over a whole region takes track_kernels' passes (the contrast never
    stored); the general path (a mask, a flat field, float frames) stores it: the same."""
    from dataclasses import replace

    scene, images, folder = filmed
    scale = scales.plain(MM_PER_PX, scene.height)
    fused = prepare(open_frames(folder, fps=scene.fps), scale, options)
    assert fused.hist is not None and fused.kept is not None
    stored = replace(fused, hist=None, kept=None)
    seen = 0
    for image in images:
        a, b = track_frame(fused, image), track_frame(stored, image)
        for name in ("detected", "centroid_px", "centroid_mm", "area_mm2", "spread_mm",
                     "orientation_deg", "blobs", "threshold", "noise", "whole"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
        assert (a.mask is None) == (b.mask is None)
        if a.mask is not None:
            assert np.array_equal(a.mask, b.mask)
        seen += a.detected
    assert seen >= 8 or options.dark is False
    flat = prepare(open_frames(folder, fps=scene.fps), scale, replace(options, flat_field=True))
    assert flat.hist is None  # a flat field: the stored contrast


def test_prepare_loads_every_kernel_a_frame_takes(filmed, tmp_path):
    """A video's frames and a folder's take the kernels that prepare loaded, with the same
    types: the first frame compiles nothing (a signature added by a frame would be a compile
    the first run waits for at its first frame)."""
    from swarmcli.experiment import track_kernels
    from tests.experiment.render import write_mp4

    scene, images, folder = filmed
    kernels = [getattr(track_kernels, name) for name in
               ("contrast_histogram", "above", "box_of", "keep_blobs", "weigh", "moments")]
    video = write_mp4(images, scene.fps, tmp_path / "clip.mp4")
    for frames in (open_frames(video), open_frames(folder, fps=scene.fps)):
        state = prepare(frames, scales.plain(MM_PER_PX, scene.height), TrackOptions())
        loaded = [len(k.signatures) for k in kernels]
        measured = [track_frame(state, f) for f in frames.frames()]
        assert sum(m.detected for m in measured) >= 8
        assert [len(k.signatures) for k in kernels] == loaded, frames.kind
