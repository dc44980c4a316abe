"""A YOLOX-6D-Pose-style single-shot pose network trained on the generated BOP data (extra: train)."""
