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
   data: [ 533.42535502126759, 0., 342.30765555603028, 0.,
       533.43167191174689, 234.83488802368907, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.28164606918621249, 0.036480712665198742,
       0.0012008756893358537, -0.0001544363539359683, 0.1245155993615689 ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 537.01222086734731, 0., 327.38856122996015, 0.,
       536.59149133754613, 249.91468705339193, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.29639092261398253, 0.13997298707378372,
       -0.000490656850999972, 8.9510095820518039e-05,
       -0.050428332788114219 ]
lens_model_1: opencv5
lens_model_2: opencv5
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99998638543383134, 0.0035007838135005151,
       0.0038695554876717925, -0.0034737484974795498,
       0.99996966551351363, -0.0069714506501900126,
       -0.0038938436482859281, 0.0069579138743526411,
       0.99996821220284793 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.3273212668234988, 0.036677212129472683,
       -0.0047695494726926295 ]
E: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ -0.00015938354480160322, 0.0050246016740068365,
       0.036642795562920889, -0.017725553317973108, 0.023134517645268138,
       3.3271970425736734, -0.025118435533881385, -3.3273487332320419,
       0.023054331501519636 ]
F: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 8.2740805346958734e-09, -2.6083913893999333e-07,
       -0.00095628015171605313, 9.2090843383337945e-07,
       -1.2019100187847074e-06, -0.092241031037980467,
       0.00046739245676779174, 0.093144247673323757, 1. ]
rt_right_left: !!opencv-matrix
   rows: 6
   cols: 1
   dt: d
   data: [ 0.0069647701774520881, 0.0038817485666705924,
       -0.0034873101752489932, -3.3273212668234988, 0.036677212129472683,
       -0.0047695494726926295 ]
baseline_squares: 3.3275268262100752
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99995731848338465, -0.007511488953467425,
       0.0053794744372333853, 0.0075301126632380975, 0.99996569635160182,
       -0.0034501483062096489, -0.0053533741507438134,
       0.0034905090972287647, 0.99997957865720655 ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99993822457419201, -0.011022364069484151,
       0.0014333616892643554, 0.011017323327541288, 0.99993325772680186,
       0.0034783154775388102, -0.0014716052829888606,
       -0.0034623087939431594, 0.99999292337281387 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 516.62767678746798, 0., 336.43111801147461, 0., 0.,
       516.62767678746798, 244.51247024536133, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 516.62767678746798, 0., 336.43111801147461,
       -1719.0924536728876, 0., 516.62767678746798, 244.51247024536133,
       0., 0., 0., 1., 0. ]
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ 1., 0., 0., -336.43111801147461, 0., 1., 0.,
       -244.51247024536133, 0., 0., 0., 516.62767678746798, 0., 0.,
       0.30052349754876706, 0. ]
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
rms_per_point_px: 0.21308333875515939
rms_per_coordinate_px: 0.15067267379164345
rms_definition: "per point: sqrt(mean |q - q_hat|^2) over inlier dots of both cameras (OpenCV\'s); per coordinate: that / sqrt(2) (mrcal\'s)"
rms_per_point_px_1: 0.20761583043027246
rms_per_point_px_2: 0.2183915191851048
epipolar_rms_px: 0.17063804170297517
epipolar_definition: "RMS over inlier dots seen by both cameras of the distance to the epipolar line of the match, in both images, distortion removed"
noise_sigma_px: 0.15349232996438647
sigma_baseline_squares: 0.0017338556113966777
sigma_T_squares: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0017354444199735991, 0.0013943967654415313,
       0.0061385516860589405 ]
sigma_rotation_deg: 0.086993244441983988
sigma_rotation_axes_deg: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.057513159956394375, 0.064979450004639283,
       0.0061426449895428063 ]
sigma_intrinsics_1: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0.33413264098157908, 0.34153169815288398, 0.45654208243399874,
       0.45302787677568795, 0.0057240767906795477, 0.04420340743563686,
       0.00010550960401612291, 0.00012689442550991881,
       0.09496371513783787 ]
sigma_intrinsics_2: !!opencv-matrix
   rows: 9
   cols: 1
   dt: d
   data: [ 0.33681660513364547, 0.3349326651010891, 0.48494406114214139,
       0.43998701231985343, 0.0033305034549466887, 0.015500517698388283,
       8.3015002505862004e-05, 0.00020721934062622443,
       0.02264025990824637 ]
sigma_intrinsics_order: fx fy cx cy then the distortion coefficients (OpenCV order); 0 when fixed
n_pairs: 13
n_pairs_used: 13
n_dots_rejected: 3
length_unit: squares
baseline: 3.3275268262100752
fix_intrinsics: 0
board: "9x6"
square: 1.
square_unit: square
parameters: "{\"detector\": \"auto\", \"model\": \"opencv5\", \"rectify\": {\"alpha\": 0.0, \"zero_disparity\": true}, \"rig\": {\"fix_intrinsics_left\": false, \"fix_intrinsics_right\": false, \"lens_model\": null, \"max_iterations\": 100, \"max_rounds\": 6, \"min_inlier_fraction\": 0.5, \"min_outlier_px\": 0.15, \"min_pair_rms_px\": 0.01, \"min_points\": 6, \"noise_px\": null, \"reject_k\": 4.0, \"reject_pair_ratio\": 3.0}}"
inputs: "{\"board\": \"9x6\", \"command\": \"\", \"left\": [\"/work/shared/data/opencv-stereo-chessboard/left01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left14.jpg\"], \"right\": [\"/work/shared/data/opencv-stereo-chessboard/right01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right14.jpg\"], \"square\": 1.0, \"square_unit\": \"square\"}"
runecal_version: "0.1.0"
