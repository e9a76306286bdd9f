%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 532.82692538920412, 0., 342.48713664264267, 0.,
       532.94571478917487, 233.85621482448531, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.28088116070523506, 0.025172443599565796,
       0.0012165704174260284, -0.00013548578145191435,
       0.16344743676882442 ]
lens_model: opencv5
rms_per_point_px: 0.19543099520503468
rms_per_coordinate_px: 0.13819058196351566
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.14268197499961613
n_views: 13
n_points: 702
n_rejected_views: 0
n_rejected_points: 0
iterations: 0
sigma_fx: 0.43792252672274357
sigma_fy: 0.45880393792276164
sigma_cx: 0.46206130174413856
sigma_cy: 0.50966121447357338
sigma_k1: 0.0054260992467949883
sigma_k2: 0.041582072903088838
sigma_p1: 0.00011172507526518991
sigma_p2: 0.00014044571291386041
sigma_k3: 0.088741009853742461
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8}"
runecal_version: "0.1.0"
