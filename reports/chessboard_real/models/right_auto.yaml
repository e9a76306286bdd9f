%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 536.77994168092209, 0., 327.09326662321268, 0.,
       536.21284097624175, 248.31770672395595, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29331206159034517, 0.11951103543938711,
       -0.00037346034259575498, 7.3329120199227418e-05,
       -0.029961146142714473 ]
lens_model: opencv5
rms_per_point_px: 0.16883709586360768
rms_per_coordinate_px: 0.11938585540100018
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.12357272141508212
n_views: 13
n_points: 653
n_rejected_views: 0
n_rejected_points: 49
iterations: 0
sigma_fx: 0.41802402885767986
sigma_fy: 0.40531726854513295
sigma_cx: 0.46158290086402887
sigma_cy: 0.47064331459029723
sigma_k1: 0.00289241983236468
sigma_k2: 0.013190814762653272
sigma_p1: 9.2532849405679e-05
sigma_p2: 0.00022124406007048873
sigma_k3: 0.018930265951458497
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8}"
runecal_version: "0.1.0"
