#!/usr/bin/env bash
# Every number in the README: calibrate the checkpoints that drive the smoother, evaluate the
# tables, run the held-out check and the benchmark. Writes results/. Run after
# scripts/train_all.sh. Usage: scripts/make_results.sh [calibrate|network|refine|heldout|bench]...
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
CK=hybrid_vb/checkpoints
steps=${*:-calibrate network refine heldout bench}
for step in $steps; do
  case $step in
    calibrate)
      # the default model drives `smooth` and the refine table; the per-scene ViewBirdiformer-I
      # models can be calibrated the same way (python -m hybrid_vb.calibration CKPT)
      # (noise scales on 60 val sequences per camera; the camera prior / feedback choice and
      # the drift again on every val sequence, the sample the shipped choice was made on)
      python -m hybrid_vb.calibration "$CK/vb_i_all_noisy.pt" --max-sequences 60 --jobs 2
      python -m hybrid_vb.calibration "$CK/vb_i_all_noisy.pt" --only camera --max-sequences 0 \
        --jobs 2
      # the rollout model smooth runs by default: test-time mirror averaging on (chosen on val
      # with 16 random cameras, two draws), then calibrated on the val part rendered with the
      # default camera and 8 random ones (40 val sequences per camera, one pass)
      python scripts/mirror_average.py "$CK/vb_r_all_noisy.pt" on --why \
        "val, 16 random cameras, seeds 7 and 8 (scripts/val_batch.py --compare)"
      python -m hybrid_vb.calibration "$CK/vb_r_all_noisy.pt" --cameras 8 --max-sequences 40 \
        --jobs 2
      # then the choices made on val with 16 random cameras (docs/RESULTS.md): the out-of-view
      # tracks' priors x10, the reprojection through the boxes' bottom centres (pixel noise
      # x1.2), and the drift ramp re-fitted. (The velocity factors x4 of the calibration
      # before the mirror averaging were not carried over: RESULTS, "test-time mirror
      # averaging", "Calibration".)
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" unseen_scale 10 --why \
        "val, 16 random cameras, seeds 7 and 8: out-of-view in95 0.69 -> 0.95 (scripts/rel_cov_check.py)"
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" pixel_sigma 1.2 --reproject foot \
        --why "val, 16 random cameras, seeds 7 and 8: seen tracks' relative rms 0.142 -> 0.127 / 0.157 -> 0.134 m, in95 0.95 (scripts/rel_cov_check.py)"
      python -m hybrid_vb.calibration "$CK/vb_r_all_noisy.pt" --only drift --cameras 8 \
        --max-sequences 40 --jobs 2
      # the camera yaw's drift term on every val sequence, 16 random cameras, and the yaw
      # drift per step of a wheel / gyroscope reading chosen on val (scripts/val_odometry.py)
      python -m hybrid_vb.calibration "$CK/vb_r_all_noisy.pt" --only yaw-drift --cameras 16 \
        --max-sequences 0 --jobs 2
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" odometry_yaw_drift_sigma \
        0.0025 --set --why "val wheel, 8 random cameras, seeds 7 / 8: yaw in95 0.958 / 0.954"
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" gyro_yaw_drift_sigma \
        0.006 --set --why "val gyro, 8 random cameras, seeds 7 / 8: yaw in95 0.959 / 0.955"
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" batch_unseen_sigma 0.166 \
        --set --why "val, 16 random cameras, seeds 7 / 8: batch out-of-view relative in95 0.825 -> 0.950 / 0.826 -> 0.956 (scripts/rel_cov_check.py --estimate batch)"
      # session 14: the relative-position priors held against the current camera, the
      # velocity factors x8 (val, then one held-out draw: RESULTS, "held against the current
      # camera")
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" vel_scale 8 --rel-anchor current \
        --why "val, 16 random cameras, seeds 7 / 8, batch: dx x0.934 / x0.960, dt x0.958 / x0.981; held out [2033, i]: dx x0.946, dt x0.968"
      # session 15: the pedestrians' constant-velocity prior x0.25, the wheel path's kept
      # (val, then one held-out draw: RESULTS, "constant-velocity prior tightened")
      acc=$(python -c "from hybrid_vb.model.checkpoint import load_checkpoint; print(load_checkpoint('$CK/vb_r_all_noisy.pt')[2]['smoother']['accel_sigma'])")
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" accel_sigma 0.25 \
        --why "val, 16 random cameras, seeds 7 / 8, batch: dx x0.845 / x0.864, dt x0.994 / x0.953; held out [2035, i]: dx x0.851, dt x0.897"
      python scripts/scale_calibration.py "$CK/vb_r_all_noisy.pt" odometry_accel_sigma "$acc" \
        --set --why "the wheel path keeps the constant-velocity prior it was chosen and checked with" ;;
    network) python -m hybrid_vb.evaluate --table network --out results ;;
    refine) python -m hybrid_vb.evaluate --table refine --out results ;;
    heldout) scripts/heldout_check.sh runs/heldout | tee results/heldout.md ;;
    bench) python -m hybrid_vb.bench --out results ;;
  esac
done
python scripts/checkpoint_table.py > results/checkpoints.md
