"""The import-mot command line for a sequence's camera (tests of levelled, undistorted and
per-frame inputs share it)."""


def import_mot_argv(seq, tracks, out, frame_step=10):
    """``python -m hybrid_vb.data`` arguments that import ``tracks`` (a MOT file written from
    ``seq``'s boxes) with ``seq``'s camera into ``out``; the frame numbers step by
    ``frame_step`` at 25 fps."""
    K = seq.intrinsics
    fx, fy, cx, cy = (float(K[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    return ["import-mot", str(tracks), "--fps", "25", "--intrinsics", repr(fx), repr(fy),
            repr(cx), repr(cy), "--image-size", *map(str, seq.image_size), "--camera-height",
            repr(float(seq.camera_height)), "--frame-step", str(frame_step), "--out", str(out)]
