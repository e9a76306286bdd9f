%YAML 1.2
---
camera_name: runecal-opencv5
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 533.14277084238006, 0., 342.19823903802614, 0.,
       533.41825222611237, 233.99057032947695, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.28856340311610734, 0.052043144800318561,
       0.0011560693841765905, 0.00047382828861214116, 0.1465712064025522 ]
lens_model: opencv5
rms_per_point_px: 0.17205062047620881
rms_per_coordinate_px: 0.1216581604460803
rms_definition: "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) = rms_per_point_px / sqrt(2)"
noise_sigma_px: 0.12581085362247188
n_views: 13
n_points: 670
n_rejected_views: 0
n_rejected_points: 32
iterations: 0
sigma_fx: 0.47369295444718468
sigma_fy: 0.48647577540999554
sigma_cx: 0.43440919172374504
sigma_cy: 0.49327758110358244
sigma_k1: 0.005633429641915183
sigma_k2: 0.044783480868604897
sigma_p1: 0.00010487347647430524
sigma_p2: 0.00013103042700862605
sigma_k3: 0.10030255053535379
target_deformation_model: quartic
target_scale_ratio_x_over_y: 0.99933978909968357
target_bow_x_squares: 0.030428515088998406
target_bow_y_squares: -0.011783234848188289
target_height_terms_squares: !!opencv-matrix
   rows: 12
   cols: 3
   dt: d
   data: [ 2., 0., -0.030428515088998406, 1., 1., 4.1362634203568013e-05,
       0., 2., 0.011783234848188289, 3., 0., -0.0014799874661170543, 2.,
       1., 0.0028503656943584606, 1., 2., -0.0055287028307925128, 0., 3.,
       0.013005186177744524, 4., 0., 0.048890280311937352, 3., 1.,
       -0.0020061124379935698, 2., 2., 0.0088771931489924558, 1., 3.,
       0.0033596969940877315, 0., 4., 2.6160121423456546e-05 ]
sigma_target_aniso: 0.00014568707012285444
sigma_target_c20: 0.0044676328685523048
sigma_target_c11: 0.0038470734732387849
sigma_target_c02: 0.0059366974022797394
sigma_target_c30: 0.0027469564977407749
sigma_target_c21: 0.0024414579436517719
sigma_target_c12: 0.0025700190844531188
sigma_target_c03: 0.0032900507914672248
sigma_target_c40: 0.0062724944797482264
sigma_target_c31: 0.0052884097163030707
sigma_target_c22: 0.005627549287536053
sigma_target_c13: 0.0066727129593568578
sigma_target_c04: 0.010141963984135716
runecal_params: "{\'model\': \'opencv5\', \'k_sigma\': 4.0, \'view_k_sigma\': 2.5, \'max_view_outlier_fraction\': 0.3, \'min_points_per_view\': 12, \'max_rejection_rounds\': 8, \'min_sigma_px\': 0.005, \'min_outlier_px\': 0.15, \'max_iterations\': 0, \'tol_px\': 0.005, \'focal\': None, \'min_views\': 8, \'fronto_parallel_deg\': 15.0, \'corner_fraction\': 0.15, \'max_focal_rel_sigma\': 0.01, \'spline_grid\': [16, 12], \'spline_coverage\': 0.8, \'deformation\': \'auto\', \'measured_scale\': None}"
runecal_version: "0.1.0"
