%YAML:1.0
---
# Simulated camera: Microsoft LifeCam HD-3000 at 640x480, values from seed 003 Table 3
# (shared/seeds/003_*.txt). The table labels f "mm"; it is in pixels (fx = fy). The
# table's skew (-1.4685) is left out on purpose: the sim camera has none (issue 2).
# Written by picker.camera.save_opencv_yaml; cv2.FileStorage reads it.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 683.23, 0.0, 322.1226, 0.0, 683.23, 222.6395, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ 0.2024, -1.2111, 0.0037, 0.0019, 0.0 ]
