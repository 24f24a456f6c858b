# Expected detections in the real stereo pair of a marker-painted Large Needle Driver
# (shared/data/real-dvrk, its README; 1920 x 1080, raw). Found by inspecting the images, not by a
# calibration or by the detector: marker centres read off 4x crops of the images, the shaft edges
# as the largest intensity gradients of column profiles at two columns per image. The images
# themselves are not in this repository. Regenerate the counts table of docs/tracker/README.md:
#   python -m rcm_control.tracking.detect_cli --expected test/data/real_markers.yaml
data: real-dvrk          # the directory shared/data/<data> beside the repository (or $RCM_REAL_DVRK_DIR)
marker_tolerance: 10.0   # [px] a detection this close to an expected centre finds it (markers: 10-15 px radius)
edge_tolerance: 6.0      # [px] a line this close to both points of an expected edge finds it
# Detection settings for these images on top of config/tracker.yaml (whose pixel values are for the
# 640 x 512 synthetic endoscope): the shaft's upper edge meets the vignetted, darker background with
# about 25 grey levels of contrast, below the default Canny thresholds; the edges are twice as wide.
settings:
  detection.line_canny_low: 15.0    # [-] Canny hysteresis thresholds on the blurred gray image
  detection.line_canny_high: 40.0   # [-]
  detection.line_merge_rho: 20.0    # [px] lines closer than this in rho (and line_merge_theta) are one
  detection.line_max_count: 2       # [-] one shaft in view: its two edges
images:
  stereo_lnd_markers_left.png:
    markers:   # [u, v] px, visible painted markers (7)
      - [797, 560]    # tip of the upper jaw
      - [857, 685]    # lower jaw
      - [942, 640]    # wrist, beside the "S" (a highlight in its lower half)
      - [1042, 597]   # wrist, right of the large highlight
      - [1005, 535]   # wrist, top, seen at a slant (specular)
      - [1055, 505]   # wrist, top, dim (in the shadow of the wrist)
      - [1177, 577]   # shaft collar (metal) below the black shaft
    shaft_edges:   # [u1, v1, u2, v2] px, two points on each of the black shaft's edges
      - [1300, 433.5, 1700, 327.0]   # upper
      - [1300, 583.5, 1700, 491.0]   # lower
  stereo_lnd_markers_right.png:
    markers:
      - [900, 570]
      - [965, 692]    # lower jaw (its paint split by a groove)
      - [1050, 647]
      - [1145, 605]
      - [1110, 542]
      - [1160, 512]   # dim
      - [1282, 582]
    shaft_edges:
      - [1400, 441.5, 1800, 336.5]
      - [1400, 592.5, 1800, 498.5]
