%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 536.90291982718998, 0., 326.52149640719864, 0.,
       536.56554225297214, 248.52444589135195, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29719576644750595, 0.14410768080842518,
       -0.00043405255988782099, 0.00029396325901973205,
       -0.061577956574204687 ]
lens_model: opencv5
rms_per_point_px: 0.15296275853347549
rms_per_coordinate_px: 0.10816100382802095
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.11198505292414607
n_views: 13
n_points: 648
n_rejected_views: 0
n_rejected_points: 54
iterations: 0
sigma_fx: 0.43743443471778282
sigma_fy: 0.42975864908029066
sigma_cx: 0.44794182854655706
sigma_cy: 0.44615604219867755
sigma_k1: 0.0026889773337185445
sigma_k2: 0.012476011152758686
sigma_p1: 8.5633872456248385e-05
sigma_p2: 0.00020749518983820351
sigma_k3: 0.018046092821472105
target_deformation_model: cubic
target_scale_ratio_x_over_y: 0.99901489336983385
target_bow_x_squares: 0.0011153329314029395
target_bow_y_squares: -0.011893642256485972
target_height_terms_squares: !!opencv-matrix
   rows: 7
   cols: 3
   dt: d
   data: [ 2., 0., -0.0011153329314029395, 1., 1.,
       -0.00085230320599570661, 0., 2., 0.011893642256485972, 3., 0.,
       0.0073661607901018607, 2., 1., 0.0030712729423475137, 1., 2.,
       -0.0083846187301774011, 0., 3., 0.013199070531473586 ]
sigma_target_aniso: 0.00015612177415157578
sigma_target_c20: 0.0013135598389631595
sigma_target_c11: 0.0010144026497089184
sigma_target_c02: 0.0010985306943433358
sigma_target_c30: 0.0022908149507121977
sigma_target_c21: 0.0020521179826234921
sigma_target_c12: 0.0021676208659900898
sigma_target_c03: 0.0027030279340889336
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8, \'deformation\': \'auto\', \'measured_scale\': None}"
runecal_version: "0.1.0"
