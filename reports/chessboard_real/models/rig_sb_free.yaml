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
   data: [ 533.75428929270583, 0., 341.64577750382824, 0.,
       533.81607570531651, 234.73841113367087, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29279040820935415, 0.080813182631663233,
       0.001309896270372721, 0.00011553518523289534, 0.07129725124836267 ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 536.62108346589469, 0., 326.82354871698351, 0.,
       536.1280540295121, 249.52141494985713, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29287109493510077, 0.11249955093192619,
       -0.00033458056101210207, 9.8496183824917057e-06,
       -0.016655634484590794 ]
lens_model_1: opencv5
lens_model_2: opencv5
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99998824248048324, 0.0035490210725988027,
       0.0033044440107879362, -0.003527571681804982, 0.9999728186129262,
       -0.0064744322800908754, -0.003327332088011383,
       0.0064626994937104108, 0.99997358083922905 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.323204054465648, 0.037887547206427161,
       -0.014036736993460386 ]
E: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ -0.00017558004747906638, 0.014281211287627819,
       0.037795666346128694, -0.025093975441684312, 0.02142705248491121,
       3.3230698745919693, -0.026164261227458917, -3.3232481888733432,
       0.021390662325111543 ]
F: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 8.8247837993790853e-09, -7.1770122326413612e-07,
       -0.00084848299953341395, 1.2624017253011026e-06,
       -1.0778051984838478e-06, -0.08940789523829723,
       0.00038779521950361485, 0.090124366096819258, 1. ]
rt_right_left: !!opencv-matrix
   rows: 6
   cols: 1
   dt: d
   data: [ 0.0064686363499825384, 0.0033159241698775621,
       -0.003538334920407876, -3.323204054465648, 0.037887547206427161,
       -0.014036736993460386 ]
baseline_squares: 3.3234496662106476
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99994050211431518, -0.0078237023427331926,
       0.0076014415095718739, 0.0078481467963846373, 0.99996411053225887,
       -0.0031912754959507331, -0.007576201108308013,
       0.0032507428506373583, 0.99996601634639848 ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99992609734773563, -0.011400066500679398,
       0.0042235443299149748, 0.011386402830562482, 0.99992990691740269,
       0.0032451629750586924, -0.0042602433623945765,
       -0.0031968321717946364, 0.999985815194675 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 515.98087889855776, 0., 333.92105102539062, 0., 0.,
       515.98087889855776, 244.01643371582031, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 515.98087889855776, 0., 333.92105102539062,
       -1714.8364797464885, 0., 515.98087889855776, 244.01643371582031,
       0., 0., 0., 1., 0. ]
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ 1., 0., 0., -333.92105102539062, 0., 1., 0.,
       -244.01643371582031, 0., 0., 0., 515.98087889855776, 0., 0.,
       0.30089217543053282, 0. ]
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
rms_per_point_px: 0.1886000151719896
rms_per_coordinate_px: 0.13336034965999957
rms_definition: "per point: sqrt(mean |q - q_hat|^2) over inlier dots of both cameras (OpenCV\'s); per coordinate: that / sqrt(2) (mrcal\'s)"
rms_per_point_px_1: 0.19306247633978199
rms_per_point_px_2: 0.18405057017260754
epipolar_rms_px: 0.11329203942373611
epipolar_definition: "RMS over inlier dots seen by both cameras of the distance to the epipolar line of the match, in both images, distortion removed"
noise_sigma_px: 0.13604096364598495
sigma_baseline_squares: 0.0016067157862695188
sigma_T_squares: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0016110280623194075, 0.0012917614508799954,
       0.0058730017015181544 ]
sigma_rotation_deg: 0.083536721515922396
sigma_rotation_axes_deg: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.054673999079002548, 0.062891324336868171,
       0.0058154096582144366 ]
sigma_intrinsics_1: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0.31590101236498008, 0.32370238211442781, 0.44384315028497018,
       0.4284873306186191, 0.0056837654271176402, 0.045960282746792168,
       9.8580981600302541e-05, 0.00012033311727515769,
       0.1033326469906013 ]
sigma_intrinsics_2: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0.3175156174143966, 0.31564854637899725, 0.46317650974007135,
       0.42474768537628566, 0.0031087970040715269, 0.014296226566256906,
       7.8559312352815817e-05, 0.00019893124518775593,
       0.02062898535695366 ]
sigma_intrinsics_order: fx fy cx cy then the distortion coefficients (OpenCV order); 0 when fixed
n_pairs: 13
n_pairs_used: 13
n_dots_rejected: 97
length_unit: squares
baseline: 3.3234496662106476
fix_intrinsics: 0
board: "9x6"
square: 1.
square_unit: square
parameters: "{\"detector\": \"sb\", \"model\": \"opencv5\", \"rectify\": {\"alpha\": 0.0, \"zero_disparity\": true}, \"rig\": {\"fix_intrinsics_left\": false, \"fix_intrinsics_right\": false, \"lens_model\": null, \"max_iterations\": 100, \"max_rounds\": 6, \"min_inlier_fraction\": 0.5, \"min_outlier_px\": 0.15, \"min_pair_rms_px\": 0.01, \"min_points\": 6, \"noise_px\": null, \"reject_k\": 4.0, \"reject_pair_ratio\": 3.0}}"
inputs: "{\"board\": \"9x6\", \"command\": \"\", \"left\": [\"/work/shared/data/opencv-stereo-chessboard/left01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left14.jpg\"], \"right\": [\"/work/shared/data/opencv-stereo-chessboard/right01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right14.jpg\"], \"square\": 1.0, \"square_unit\": \"square\"}"
runecal_version: "0.1.0"
