%YAML 1.2
---
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1100., 0., 639.5, 0., 1100., 359.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.12, 0.029999999999999999, 0., 0., 0. ]
floor_to_camera_rvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 2.993239667170275, -9.1641534437024155e-17,
       6.8101423873289218e-18 ]
floor_to_camera_tvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.65000000000000002, 0.64177437443589214, 1.92629843282847 ]
board: (the camera model the run used)
n_views: 0
calibration_time: ""
