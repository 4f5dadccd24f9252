"""Calibration: target layouts, detection, intrinsics, turntable bundle adjustment, lights."""
