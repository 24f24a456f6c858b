"""Image-based lumped-error tool tracker (Richter et al. 2021) and its synthetic stereo endoscope.

Importing this package imports neither rclpy nor cv2; ``markers``, ``lines`` and ``render`` use cv2.
"""
