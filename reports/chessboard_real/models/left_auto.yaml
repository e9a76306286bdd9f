%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 532.93836393662048, 0., 342.51438242289169, 0.,
       533.11263087155646, 234.11409530425519, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29337151441977949, 0.062866312234804045,
       0.0012370387348084996, 0.00054643392869652824, 0.1431476683377346 ]
lens_model: opencv5
rms_per_point_px: 0.18673998109190129
rms_per_coordinate_px: 0.13204510694873106
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.13655234931201601
n_views: 13
n_points: 670
n_rejected_views: 0
n_rejected_points: 32
iterations: 0
sigma_fx: 0.44328690427473744
sigma_fy: 0.46544998345875221
sigma_cx: 0.46517139353686326
sigma_cy: 0.51331500148639242
sigma_k1: 0.0058812929846113653
sigma_k2: 0.047330638664793118
sigma_p1: 0.00011076395444449816
sigma_p2: 0.00013942353266370853
sigma_k3: 0.10648677459194242
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8}"
runecal_version: "0.1.0"
