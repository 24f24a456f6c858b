"""Image-based lumped-error tool tracker (Richter et al. 2021) and its synthetic stereo endoscope.

The tracker (:mod:`.tracker`) composes: :mod:`.features` (detection in search windows, with
:mod:`.markers`, :mod:`.lines`, :mod:`.silhouette`), :mod:`.projection` (what a state shows),
:mod:`.likelihood`, :mod:`.particle_filter`, :mod:`.motion`, :mod:`.drift`, :mod:`.fit`,
:mod:`.output_filter` and :mod:`.initialisation`; settings in :mod:`.config`. Importing this
package imports neither rclpy nor cv2; the detection modules and :mod:`.render` use cv2.
"""
