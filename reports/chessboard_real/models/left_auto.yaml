%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 533.17288386658049, 0., 342.45309345626055, 0.,
       533.3398922209866, 233.99047636751831, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.27727624711531634, 0.0021270908088453847,
       0.001186662650628834, -0.00016828047069966925, 0.2093205371311353 ]
lens_model: opencv5
rms_per_point_px: 0.18770736687687511
rms_per_coordinate_px: 0.13272915199730953
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.13704304068999648
n_views: 13
n_points: 702
n_rejected_views: 0
n_rejected_points: 0
iterations: 0
sigma_fx: 0.48070253851227585
sigma_fy: 0.49371971444026169
sigma_cx: 0.44776474362483987
sigma_cy: 0.50256672194941776
sigma_k1: 0.0053566712256597395
sigma_k2: 0.040581258718613296
sigma_p1: 0.0001080580438524118
sigma_p2: 0.00013606127443820863
sigma_k3: 0.086474134811741196
target_deformation_model: quadratic
target_scale_ratio_x_over_y: 1.0000288966087931
target_bow_x_squares: 0.001881765413284899
target_bow_y_squares: -0.013725232865878779
target_height_terms_squares: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 2., 0., -0.001881765413284899, 1., 1., 0.0017906297886581581,
       0., 2., 0.013725232865878779 ]
sigma_target_aniso: 0.00015404934505421238
sigma_target_c20: 0.0014490604796515672
sigma_target_c11: 0.001229539878693077
sigma_target_c02: 0.0013498267464031898
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8, \'deformation\': \'auto\', \'measured_scale\': None}"
runecal_version: "0.1.0"
