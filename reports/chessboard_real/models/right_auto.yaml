%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 537.02678592319387, 0., 327.5034815993007, 0.,
       536.68241919145464, 249.13726654686781, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.30134356435914422, 0.17026058712469258,
       -0.00076244995247926061, 0.0003703554779924689,
       -0.092404139315272915 ]
lens_model: opencv5
rms_per_point_px: 0.19583774587509062
rms_per_coordinate_px: 0.13847819812056439
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.1429789390962023
n_views: 13
n_points: 702
n_rejected_views: 0
n_rejected_points: 0
iterations: 0
sigma_fx: 0.52623051110390717
sigma_fy: 0.51705694125299717
sigma_cx: 0.52655026390568427
sigma_cy: 0.50742686939512782
sigma_k1: 0.0032222536441816646
sigma_k2: 0.014884722409080172
sigma_p1: 0.00010160241187392275
sigma_p2: 0.0002367010265602283
sigma_k3: 0.021609399811550162
target_deformation_model: quadratic
target_scale_ratio_x_over_y: 0.9993152897118569
target_bow_x_squares: 0.0038314312721167395
target_bow_y_squares: -0.013991861815352677
target_height_terms_squares: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 2., 0., -0.0038314312721167395, 1., 1.,
       -0.00084999168859252992, 0., 2., 0.013991861815352677 ]
sigma_target_aniso: 0.00017794680294810179
sigma_target_c20: 0.0015149478312370564
sigma_target_c11: 0.0011711079854605159
sigma_target_c02: 0.001332111462472153
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8, \'deformation\': \'auto\', \'measured_scale\': None}"
runecal_version: "0.1.0"
