"""Val-only: the best camera error any estimator could reach from wheel odometry and *exact*
boxes under the graph's motion model (issue "Odometry fusion"'s wheel clause: hybrid dt at most
0.8x dead reckoning).

A Bayesian Cramer-Rao bound, linearised at the truth. The unknowns are the wheel's errors on one
sequence, ``theta = [b, ds, n_1..n_K, m_1..m_K]`` (the yaw bias per step, the scale error, each
step's yaw noise, each step's 2-d translation noise; K = T - 1), with the simulator's priors
(``hybrid_vb.data.odometry.OdometryConfig``). A camera estimated with errors ``theta`` carries
every pedestrian seen from it (their positions relative to the camera exact: exact boxes, no
depth noise) along with it; the pedestrians' constant-velocity model sees ``theta`` only through
their second differences ``p(t+1) - 2 p(t) + p(t-1)``, white with std ``sigma_a`` per axis. With
``A`` their Jacobian with respect to ``theta`` (numerical, at the truth) divided by ``sigma_a``,
and ``P0`` the prior, the error of the best estimate has covariance ``P = (A'A + P0^-1)^-1``;
optionally the camera's own constant-velocity prior (``cam_accel_sigma`` on the change of its
step, as the smoother's ``factors/camera_motion.py``) is added to ``A``. Camera errors are
drawn from ``P`` (and, for dead reckoning, from ``P0``), integrated, and scored as ``dt``.

A variant weights each track's second differences by their measured autocovariance (lags 0-3 or
0-6; the walks are not white): the best linear estimator with their second-order statistics.

The bound is optimistic: exact relative positions, the model's own Gaussian white acceleration,
the wheel's noise model known exactly. Each sequence is rendered with one of K random cameras
(scripts/absmotion_probe.py), which decides who is seen when.

    python scripts/odometry_bound.py --cameras 16

``--files DIR ...`` takes written sequence files instead (each DIR one scene's ``*.npz`` with
ground truth, rendered with one camera: e.g. ``scripts/odometry_check.sh``'s OUT/SCENE/seq),
grouped by folder: a bound on files already scored, which chooses nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import integrate, val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.data.odometry import OdometryConfig  # noqa: E402
from hybrid_vb.metrics import gt_in_first_camera  # noqa: E402

CHECKPOINT = "hybrid_vb/checkpoints/vb_r_all_noisy.pt"  # its calibration's cam_accel_sigma
STAND_STEP = 0.01  # m per step: a true step shorter than this is "standing" (the oracle's)
STAND_SIGMA = 0.005  # m per step: the zero-velocity factor an oracle puts on such a step


class NotPositive(ValueError):
    """A measured autocovariance that is not positive definite over some track's run."""


class Sequence1:
    """One sequence's truth, seen pedestrians and the wheel's error model."""

    def __init__(self, seq, cfg: OdometryConfig):
        self.cam_gt, pos_gt = gt_in_first_camera(seq)
        self.g = geo.pose_between(self.cam_gt[:-1], self.cam_gt[1:])  # (K, 3) true steps
        self.K = len(self.g)
        self.pos = pos_gt
        self.rel = geo.transform_to(self.cam_gt[:, None, :], pos_gt)  # (T, N, 2) exact
        seen = seq.observed & np.isfinite(pos_gt[..., 0])
        self.seen = seen
        self.triple = seen[:-2] & seen[1:-1] & seen[2:]  # (T - 2, N)
        step_len = np.linalg.norm(pos_gt[1:] - pos_gt[:-1], axis=-1)
        with np.errstate(invalid="ignore"):  # the oracle's standing steps, seen at both ends
            self.stand = seen[:-1] & seen[1:] & (step_len < STAND_STEP)  # (T - 1, N)
        step = np.linalg.norm(self.g[:, :2], axis=1)
        xy = cfg.noise_frac * step + cfg.noise_floor
        self.prior_std = np.concatenate([[cfg.yaw_bias_std, cfg.scale_std],
                                         np.full(self.K, cfg.yaw_noise), np.repeat(xy, 2)])

    def steps(self, theta: np.ndarray) -> np.ndarray:
        """(K, 3) readings with errors ``theta`` (the truth at 0)."""
        K = self.K
        b, ds, n, m = theta[0], theta[1], theta[2:2 + K], theta[2 + K:].reshape(K, 2)
        out = self.g.copy()
        out[:, :2] = (1 + ds) * self.g[:, :2] + m
        out[:, 2] = self.g[:, 2] + b + n
        return out

    def residuals(self, theta: np.ndarray, sigma_a: float, cam_accel, stand: bool = False
                  ) -> np.ndarray:
        st = self.steps(theta)
        cam = integrate(st)
        p = geo.transform_from(cam[:, None, :], self.rel)  # (T, N, 2)
        acc = (p[2:] - 2 * p[1:-1] + p[:-2])[self.triple].ravel() / sigma_a
        if stand:
            acc = np.concatenate([acc, (p[1:] - p[:-1])[self.stand].ravel() / STAND_SIGMA])
        if cam_accel is None:
            return acc
        dstep = (st[1:] - st[:-1]) / np.asarray(cam_accel)
        return np.concatenate([acc, dstep.ravel()])

    def posterior(self, sigma_a: float, cam_accel=None, stand: bool = False, h: float = 1e-6
                  ) -> np.ndarray:
        """(n_theta, n_theta): exact boxes; ``stand``: the oracle's zero-velocity factors."""
        n = len(self.prior_std)
        r0 = self.residuals(np.zeros(n), sigma_a, cam_accel, stand)
        A = np.empty((len(r0), n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            A[:, j] = (self.residuals(e, sigma_a, cam_accel, stand)
                       - self.residuals(-e, sigma_a, cam_accel, stand)) / (2 * h)
        info = A.T @ A + np.diag(self.prior_std ** -2.0)
        return np.linalg.inv(info)

    def posterior_corr(self, acov: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """Exact boxes, the walk's second differences a stationary Gaussian series per track and
        axis with autocovariance ``acov[d]`` at lag d (m^2 per step^4; 0 beyond its length):
        each track's run of consecutive second differences weighted by the inverse of its
        Toeplitz covariance. ``acov = [sigma_a^2]`` is ``posterior(sigma_a)``. (n, n)."""
        n = len(self.prior_std)
        dP = np.empty((n,) + self.rel.shape)
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            dP[j] = (geo.transform_from(integrate(self.steps(e))[:, None, :], self.rel)
                     - geo.transform_from(integrate(self.steps(-e))[:, None, :], self.rel)
                     ) / (2 * h)
        dA = dP[:, 2:] - 2 * dP[:, 1:-1] + dP[:, :-2]  # (n, T - 2, N, 2)
        info = np.diag(self.prior_std ** -2.0)
        for i in range(self.triple.shape[1]):
            for run in _runs(self.triple[:, i]):
                m = len(run)
                S = np.zeros((m, m))
                for d, c in enumerate(acov[:m]):
                    S += c * (np.eye(m, k=d) + (np.eye(m, k=-d) if d else 0))
                if np.linalg.eigvalsh(S).min() <= 0:  # a short sample's estimate can be
                    raise NotPositive(f"the measured autocovariance ({len(acov) - 1} lags) is "
                                      f"not a covariance over a run of {m} steps")
                Si = np.linalg.inv(S)
                for ax in (0, 1):
                    J = dA[:, run, i, ax].T  # (m, n)
                    info += J.T @ Si @ J
        return np.linalg.inv(info)

    def posterior_boxes(self, accel_info: float, box_px: tuple[float, float], intrinsics,
                        camera_height: float, cam_accel=None, stand: bool = False,
                        h: float = 1e-6) -> np.ndarray:
        """The same with noisy boxes: every seen pedestrian position an unknown, measured from
        the camera through its feet with pixel noise ``box_px = (sigma_u, sigma_v)``; the
        constant-velocity model's information ``accel_info`` per axis (1 / sigma^2 for a
        Gaussian, the density's Fisher information otherwise). (n_theta, n_theta)."""
        n = len(self.prior_std)
        C = np.empty((self.K + 1, 3, n))  # d camera_t / d theta
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            C[:, :, j] = (integrate(self.steps(e)) - integrate(self.steps(-e))) / (2 * h)
        seen = np.argwhere(self.seen)  # (M, 2) [t, i]
        idx = -np.ones(self.seen.shape, dtype=int)
        idx[seen[:, 0], seen[:, 1]] = np.arange(len(seen))
        N = n + 2 * len(seen)
        lam = np.zeros((N, N))
        lam[:n, :n] += np.diag(self.prior_std ** -2.0)
        fx, fy = intrinsics[0, 0], intrinsics[1, 1]
        Jrot = np.array([[0.0, -1.0], [1.0, 0.0]])
        for (t, i), k in zip(seen, range(len(seen))):
            X, Y = self.rel[t, i]
            dXdv = -X ** 2 / (fy * camera_height)
            Juv = np.array([[0.0, dXdv], [-X / fx, Y / X * dXdv]])  # d(X, Y) / d(u, v)
            S = Juv @ np.diag(np.square(box_px)) @ Juv.T
            W = np.linalg.inv(S)
            c = self.cam_gt[t]
            Rt = geo.rot2(c[2]).T
            Jp = Rt
            Jc = np.hstack([-Rt, (-Jrot @ Rt @ (self.pos[t, i] - c[:2]))[:, None]])
            Jth = Jc @ C[t]
            sl = slice(n + 2 * k, n + 2 * k + 2)
            lam[:n, :n] += Jth.T @ W @ Jth
            lam[:n, sl] += Jth.T @ W @ Jp
            lam[sl, :n] += Jp.T @ W @ Jth
            lam[sl, sl] += Jp.T @ W @ Jp
        for t, i in np.argwhere(self.triple):  # frames t, t + 1, t + 2
            ks = [idx[t, i], idx[t + 1, i], idx[t + 2, i]]
            for a_, ca in zip(ks, (1.0, -2.0, 1.0)):
                for b_, cb in zip(ks, (1.0, -2.0, 1.0)):
                    lam[n + 2 * a_:n + 2 * a_ + 2, n + 2 * b_:n + 2 * b_ + 2] += (
                        ca * cb * accel_info * np.eye(2))
        if stand:
            for t, i in np.argwhere(self.stand):  # frames t, t + 1
                ks = [idx[t, i], idx[t + 1, i]]
                for a_, ca in zip(ks, (-1.0, 1.0)):
                    for b_, cb in zip(ks, (-1.0, 1.0)):
                        lam[n + 2 * a_:n + 2 * a_ + 2, n + 2 * b_:n + 2 * b_ + 2] += (
                            ca * cb * STAND_SIGMA ** -2 * np.eye(2))
        if cam_accel is not None:
            D = np.empty((self.K, 3, n))  # d step / d theta
            for j in range(n):
                e = np.zeros(n)
                e[j] = h
                D[:, :, j] = (self.steps(e) - self.steps(-e)) / (2 * h)
            Wc = np.diag(np.asarray(cam_accel) ** -2.0)
            for t in range(self.K - 1):
                Jd = D[t + 1] - D[t]
                lam[:n, :n] += Jd.T @ Wc @ Jd
        return np.linalg.inv(lam)[:n, :n]

    def dt_draws(self, cov: np.ndarray, rng: np.random.Generator, draws: int) -> np.ndarray:
        """(draws * K,) camera position errors of estimates whose errors have covariance
        ``cov`` (frames t >= 1)."""
        L = np.linalg.cholesky(cov + 1e-18 * np.eye(len(cov)))
        out = []
        for _ in range(draws):
            cam = integrate(self.steps(L @ rng.standard_normal(len(cov))))
            out.append(np.linalg.norm(cam[1:, :2] - self.cam_gt[1:, :2], axis=1))
        return np.concatenate(out)


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the runs of consecutive True in a 1-d mask."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def accel_autocov(seqs, lags: int) -> np.ndarray:
    """(lags + 1,) the seen pedestrians' true second differences' autocovariance at lags
    0..lags along each track (both axes pooled; m^2 per step^4)."""
    num, den = np.zeros(lags + 1), np.zeros(lags + 1)
    for s in seqs:
        _, pos = gt_in_first_camera(s)
        seen = s.observed & np.isfinite(pos[..., 0])
        tr = seen[:-2] & seen[1:-1] & seen[2:]
        a = np.where(tr[..., None], pos[2:] - 2 * pos[1:-1] + pos[:-2], 0.0)
        for d in range(lags + 1):
            m = tr[d:] & tr[:len(tr) - d]
            num[d] += np.sum((a[d:] * a[:len(a) - d])[m])
            den[d] += 2 * m.sum()
    return num / den


def accel_samples(seqs) -> np.ndarray:
    """The seen pedestrians' true second differences (m per step^2), both axes pooled."""
    a = []
    for s in seqs:
        _, pos = gt_in_first_camera(s)
        seen = s.observed & np.isfinite(pos[..., 0])
        tr = seen[:-2] & seen[1:-1] & seen[2:]
        a.append((pos[2:] - 2 * pos[1:-1] + pos[:-2])[tr].ravel())
    return np.concatenate(a)


def mixture_fisher(a: np.ndarray, k: int = 3, iters: int = 300) -> tuple[float, np.ndarray,
                                                                        np.ndarray]:
    """A zero-mean Gaussian scale mixture fitted to ``a`` by EM; its Fisher information for a
    location shift, ``E[(f'/f)^2]`` (1 / m^2), and the weights and stds."""
    s = np.quantile(np.abs(a), np.linspace(0.3, 0.95, k))
    w = np.full(k, 1.0 / k)
    for _ in range(iters):
        lik = w * np.exp(-0.5 * (a[:, None] / s) ** 2) / s
        r = lik / lik.sum(1, keepdims=True)
        w = r.mean(0)
        s = np.sqrt((r * a[:, None] ** 2).sum(0) / r.sum(0))
    x = np.linspace(-12 * s.max(), 12 * s.max(), 400001)
    g = w * np.exp(-0.5 * (x[:, None] / s) ** 2) / (s * np.sqrt(2 * np.pi))
    f, df = g.sum(1), (-x[:, None] / s ** 2 * g).sum(1)
    info = float(np.sum(df ** 2 / np.maximum(f, 1e-300)) * (x[1] - x[0]))
    return info, w, s


def files_by_folder(dirs):
    """``(sequences, camera index per sequence, description)`` from folders of sequence files
    with ground truth, one scene and camera per folder (the folder's name is the scene)."""
    from dataclasses import replace

    from hybrid_vb.sequence import load_sequence

    seqs, cam_of = [], []
    for c, d in enumerate(dirs):
        files = sorted(Path(d).glob("*.npz"))
        if not files:
            sys.exit(f"error: --files {d}: no .npz files there")
        name = Path(d).name if Path(d).name != "seq" else Path(d).parent.name
        for f in files:
            q = load_sequence(f)
            if not q.has_ground_truth:
                sys.exit(f"error: --files {f}: no ground truth (gt_camera, gt_positions)")
            seqs.append(replace(q, scene=name))
            cam_of.append(c)
    return seqs, np.array(cam_of), f"files in {len(dirs)} folders, one camera each"


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--draws", type=int, default=40, help="error draws per sequence")
    p.add_argument("--files", nargs="+", type=Path, default=None, metavar="DIR",
                   help="sequence files instead of val, one folder per scene (its camera)")
    a = p.parse_args()
    cfg = OdometryConfig(kind="wheel")
    if a.files is None:
        seqs, cam_of, _ = val_sequences(a.cameras, a.seed)
        what = f"val sequences, {a.cameras} random cameras (seed {a.seed})"
    else:
        seqs, cam_of, what = files_by_folder(a.files)
    scenes = sorted({q.scene for q in seqs})
    print(f"{len(seqs)} {what}, mean length "
          f"{np.mean([q.T for q in seqs]):.1f} frames, "
          f"{np.mean([q.observed.sum(1).mean() for q in seqs]):.1f} people in view on average; "
          "the seen pedestrians' true second differences per axis (m per step^2):")
    one = [Sequence1(q, cfg) for q in seqs]
    rms = {}
    for sc in scenes + ["all"]:
        group = [q for q in seqs if sc in ("all", q.scene)]
        x = accel_samples(group)
        rms[sc] = float(np.sqrt(np.mean(x ** 2)))
        one_sc = [o for o, q in zip(one, seqs) if sc in ("all", q.scene)]
        st = sum(int(o.stand.sum()) for o in one_sc) / sum(
            int((o.seen[:-1] & o.seen[1:]).sum()) for o in one_sc)
        flat = np.mean(np.abs(x) < 0.002)
        print(f"  {sc}: rms {rms[sc]:.4f}, 1.4826 MAD {1.4826 * np.median(np.abs(x)):.4f}, "
              f"|a| < 2 mm on {flat:.1%} of {x.size}; steps shorter than {STAND_STEP} m "
              f"(standing) {st:.1%}")
    info, w, s = mixture_fisher(accel_samples(seqs))
    print(f"a {len(w)}-Gaussian scale mixture fitted to all of them (weights "
          f"{np.round(w, 3).tolist()}, stds {np.round(s, 4).tolist()}) has the Fisher "
          f"information of a Gaussian of std {info ** -0.5:.4f}: the UCY files' "
          "piecewise-straight splines (students: |a| < 2 mm while moving), an annotation "
          "artefact, not a walk\n")
    cam_accel = tuple(torch.load(CHECKPOINT, map_location="cpu", weights_only=True)[
        "calibration"]["smoother"]["cam_accel_sigma"])
    px = (np.sqrt(0.5), 1.0)  # the noisy condition: 1 px per box edge; u of the foot = mean
    # (boxes, 1 / sigma_a^2 by scene or None: the mixture, the camera's CV, the standing oracle)
    variants = {
        "dead reckoning (the prior)": None,
        "exact boxes, Gaussian CV at the scene's rms": ("exact", "rms", None, False),
        "noisy boxes, Gaussian CV at the scene's rms": ("noisy", "rms", None, False),
        "... and the camera's CV": ("noisy", "rms", cam_accel, False),
        "exact boxes, rms, + standing people held still (oracle)": ("exact", "rms", None, True),
        "noisy boxes, rms, + standing people held still (oracle)": ("noisy", "rms", None, True),
        "exact boxes, the mixture's information (the artefact)": ("exact", "mix", None, False),
        "exact boxes, Gaussian walk with the measured autocovariance, lags <= 3":
            ("exact", 3, None, False),
        "exact boxes, the same, lags <= 6": ("exact", 6, None, False),
    }
    acov = {sc: accel_autocov([q for q in seqs if q.scene == sc], 6) for sc in scenes}
    r0 = rms[seqs[0].scene]  # self-check: lag 0 alone is the white bound
    P_w, P_c = one[0].posterior(r0), one[0].posterior_corr(np.array([r0 ** 2]))
    assert np.abs(P_w - P_c).max() <= 1e-8 * np.abs(P_w).max(), "posterior_corr != posterior"
    for sc in scenes:
        print(f"  {sc}: autocorrelation of the second differences at lags 1-6 "
              + " / ".join(f"{x:+.2f}" for x in acov[sc][1:] / acov[sc][0]))
    rng_seed = 20261223
    base = None
    rows = []
    for name, v in variants.items():
        rng = np.random.default_rng(rng_seed)  # the same draws for every variant
        dts, var_b, var_s, per_cam, per_sc = [], [], [], {}, {}
        try:
            for q, s1, c in zip(seqs, one, cam_of):
                if v is None:
                    P = np.diag(s1.prior_std ** 2)
                else:
                    ai = info if v[1] == "mix" else rms[q.scene] ** -2
                    if isinstance(v[1], int):
                        P = s1.posterior_corr(acov[q.scene][:v[1] + 1])
                    elif v[0] == "exact":
                        P = s1.posterior(ai ** -0.5, v[2], v[3])
                    else:
                        P = s1.posterior_boxes(ai, px, q.intrinsics, q.camera_height, v[2],
                                               v[3])
                d = s1.dt_draws(P, rng, a.draws)
                dts.append(d)
                per_cam.setdefault(int(c), []).append(d)
                per_sc.setdefault(q.scene, []).append(d)
                var_b.append(P[0, 0])
                var_s.append(P[1, 1])
        except NotPositive as exc:
            print(f"  {name}: skipped on {q.scene}, {exc}", flush=True)
            continue
        dt = float(np.concatenate(dts).mean())
        pc = np.array([np.concatenate(per_cam[c]).mean() for c in sorted(per_cam)])
        ps = np.array([np.concatenate(per_sc[sc]).mean() for sc in scenes])
        if base is None:
            base = (dt, pc, ps)
        rows.append((name, dt, dt / base[0], pc / base[1], ps / base[2],
                     np.sqrt(np.mean(var_b)), np.sqrt(np.mean(var_s))))
        print(f"  {name}: dt {dt:.3f}", flush=True)
    src = "val" if a.files is None else "files"
    print(f"\n| best estimate ({src}) | dt | / dead reckoning | per camera, min - max | per scene "
          f"({', '.join(scenes)}) | yaw bias std left [rad/step] | scale std left |\n"
          "|---|---:|---:|---|---|---:|---:|")
    for name, dt, r, pc, ps, sb, ss in rows:
        print(f"| {name} | {dt:.3f} | x{r:.3f} | x{pc.min():.2f} - x{pc.max():.2f} | "
              + ", ".join(f"x{x:.2f}" for x in ps) + f" | {sb:.4f} | {ss:.4f} |")


if __name__ == "__main__":
    main()
