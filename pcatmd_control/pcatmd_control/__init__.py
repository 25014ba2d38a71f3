"""PCA-ATMD controller side: pure models and design tools (no rclpy), plus thin ROS 2 nodes.

Paper: Lai et al., "Phase-control absolute-acceleration-feedback active tuned mass damper for
MDOF building structures" (text in shared/paper/pca-atmd-mdof.txt). Equation numbers in the
docstrings refer to it.
"""

__version__ = "0.1.0"
