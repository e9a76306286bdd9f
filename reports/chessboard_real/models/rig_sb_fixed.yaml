%YAML 1.2
---
image_width: 640
image_height: 480
image_width_2: 640
image_height_2: 480
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 533.14277084238006, 0., 342.19823903802614, 0.,
       533.41825222611237, 233.99057032947695, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.28856340311610734, 0.052043144800318561,
       0.0011560693841765905, 0.00047382828861214116, 0.1465712064025522 ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 536.90291982718998, 0., 326.52149640719864, 0.,
       536.56554225297214, 248.52444589135195, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29719576644750595, 0.14410768080842518,
       -0.00043405255988782099, 0.00029396325901973205,
       -0.061577956574204687 ]
lens_model_1: opencv5
lens_model_2: opencv5
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99998047346918073, 0.0037928364323959948,
       0.0049665956298260028, -0.0037627228561153544,
       0.99997456735327639, -0.0060585941715664516,
       -0.0049894485728569481, 0.0060397879453472107,
       0.99996931271140221 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.3243213317529841, 0.038783631802524442,
       0.0020017876007880483 ]
E: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ -0.00018597676438874143, -0.0017674917781935098,
       0.038794569656713296, -0.014584781811612067, 0.020085788358924446,
       3.3242292594144347, -0.026274374636683979, -3.324383885434639,
       0.019948091228753455 ]
F: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.4158531306382993e-09, 8.9440463894580504e-08,
       -0.0010713161174407669, 7.3887999978690388e-07,
       -1.0170411138722865e-06, -0.089800832984252552,
       0.00052751106667642386, 0.090543481748196486, 1. ]
rt_right_left: !!opencv-matrix
   rows: 6
   cols: 1
   dt: d
   data: [ 0.0060492673262651413, 0.0049780848639210864,
       -0.0037778272742562749, -3.3243213317529841, 0.038783631802524442,
       0.0020017876007880483 ]
baseline_squares: 3.3245481638859324
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99995914490779603, -0.0078765977973114937,
       0.0044348305952665694, 0.007889913792691482, 0.99996439453026487,
       -0.0029931475179958466, -0.0044110968718927852,
       0.0030280156637598385, 0.99998568657032627 ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99993177053789961, -0.01166583544309918,
       -0.00060212320655424439, 0.011667595363331864,
       0.99992740949622938, 0.0030071509103242987,
       0.00056699857045491007, -0.0030139710639682038,
       0.99999529723446534 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 516.46353620151581, 0., 336.98234939575195, 0., 0.,
       516.46353620151581, 243.33428955078125, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 516.46353620151581, 0., 336.98234939575195,
       -1717.0079009927854, 0., 516.46353620151581, 243.33428955078125,
       0., 0., 0., 1., 0. ]
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ 1., 0., 0., -336.98234939575195, 0., 1., 0.,
       -243.33428955078125, 0., 0., 0., 516.46353620151581, 0., 0.,
       0.30079275459530103, 0. ]
roi1: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0., 0., 640., 480. ]
roi2: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0., 0., 640., 480. ]
rms_per_point_px: 0.19129174757268635
rms_per_coordinate_px: 0.13526369189367179
rms_definition: "per point: sqrt(mean |q - q_hat|^2) over inlier dots of both cameras (OpenCV\'s); per coordinate: that / sqrt(2) (mrcal\'s)"
rms_per_point_px_1: 0.19600819151062712
rms_per_point_px_2: 0.18645603835638583
epipolar_rms_px: 0.1177077320501512
epipolar_definition: "RMS over inlier dots seen by both cameras of the distance to the epipolar line of the match, in both images, distortion removed"
noise_sigma_px: 0.13748909587346922
sigma_baseline_squares: 0.0014029719788345464
sigma_T_squares: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0014028631704201026, 0.0012406897178511372,
       0.00078488427147407967 ]
sigma_rotation_deg: 0.0091306364292443546
sigma_rotation_axes_deg: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0056165115298431453, 0.0062909935008877626,
       0.003499531484352017 ]
sigma_intrinsics_1: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0., 0., 0., 0., 0., 0., 0., 0., 0. ]
sigma_intrinsics_2: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0., 0., 0., 0., 0., 0., 0., 0., 0. ]
sigma_intrinsics_order: fx fy cx cy then the distortion coefficients (OpenCV order); 0 when fixed
n_pairs: 13
n_pairs_used: 13
n_dots_rejected: 96
length_unit: squares
baseline: 3.3245481638859324
fix_intrinsics: 1
board: "9x6"
square: 1.
square_unit: square
parameters: "{\"detector\": \"sb\", \"model\": \"opencv5\", \"rectify\": {\"alpha\": 0.0, \"zero_disparity\": true}, \"rig\": {\"fix_intrinsics_left\": true, \"fix_intrinsics_right\": true, \"lens_model\": null, \"max_iterations\": 100, \"max_rounds\": 6, \"min_inlier_fraction\": 0.5, \"min_outlier_px\": 0.15, \"min_pair_rms_px\": 0.01, \"min_points\": 6, \"noise_px\": null, \"reject_k\": 4.0, \"reject_pair_ratio\": 3.0}}"
inputs: "{\"board\": \"9x6\", \"command\": \"\", \"left\": [\"/work/shared/data/opencv-stereo-chessboard/left01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left14.jpg\"], \"right\": [\"/work/shared/data/opencv-stereo-chessboard/right01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right14.jpg\"], \"square\": 1.0, \"square_unit\": \"square\"}"
runecal_version: "0.1.0"
