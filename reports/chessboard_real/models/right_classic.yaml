%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 537.45271433908715, 0., 327.58627663171245, 0.,
       536.96870233738662, 248.88218575629892, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29754827898086272, 0.14968262352674808,
       -0.00075971321692023413, 0.00032614487563782082,
       -0.066019310965384964 ]
lens_model: opencv5
rms_per_point_px: 0.20702914557202962
rms_per_coordinate_px: 0.14639171273723903
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.15114965434070118
n_views: 13
n_points: 702
n_rejected_views: 0
n_rejected_points: 0
iterations: 0
sigma_fx: 0.48230386380151163
sigma_fy: 0.4678525402541362
sigma_cx: 0.52130093293885249
sigma_cy: 0.52523585489490432
sigma_k1: 0.0033829128507621604
sigma_k2: 0.015592079883779378
sigma_p1: 0.00010630197399039037
sigma_p2: 0.00024768195650338391
sigma_k3: 0.022654029901825724
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8}"
runecal_version: "0.1.0"
