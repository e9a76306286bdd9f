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
   data: [ 533.17288386658049, 0., 342.45309345626055, 0.,
       533.3398922209866, 233.99047636751831, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.27727624711531634, 0.0021270908088453847,
       0.001186662650628834, -0.00016828047069966925, 0.2093205371311353 ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 537.02678592319387, 0., 327.5034815993007, 0.,
       536.68241919145464, 249.13726654686781, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.30134356435914422, 0.17026058712469258,
       -0.00076244995247926061, 0.0003703554779924689,
       -0.092404139315272915 ]
lens_model_1: opencv5
lens_model_2: opencv5
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99998604235575916, 0.0037057830810683042,
       0.0037659348669296321, -0.003679251438552572, 0.99996853577526412,
       -0.0070278423663459886, -0.00379186003404625,
       0.0070138884529458165, 0.99996821307792172 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.3260115131708505, 0.036627310164876588,
       -0.0068030755797686667 ]
E: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ -0.00016391585918225723, 0.0070597613940976221,
       0.036578334952641491, -0.019414750754430221, 0.023303063024211135,
       3.3258801695625215, -0.024389566289435543, -3.3260425956634401,
       0.023236748558784878 ]
F: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 8.502468309335884e-09, -3.6608173036113613e-07,
       -0.00092886885988419446, 1.0077073963627413e-06,
       -1.209148444716089e-06, -0.092102304936341278,
       0.00042555564690054771, 0.093042632144764895, 1. ]
rt_right_left: !!opencv-matrix
   rows: 6
   cols: 1
   dt: d
   data: [ 0.0070209557564627576, 0.0037789460785894575,
       -0.003692564776343108, -3.3260115131708505, 0.036627310164876588,
       -0.0068030755797686667 ]
baseline_squares: 3.3262201411560706
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99995608032804573, -0.0072914489960209748,
       0.005888309308207447, 0.0073120025741402221, 0.99996722332106991,
       -0.0034766221976500681, -0.0058627666955512088,
       0.0035195248383625864, 0.99997662018248479 ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0.99993727775782515, -0.011011691532883925,
       0.0020452872302685419, 0.011004469400856504, 0.99993329058440983,
       0.003509420784103919, -0.0020837954494863382,
       -0.0034866933646221518, 0.9999917503489244 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 517.49398722530907, 0., 336.11313629150391, 0., 0.,
       517.49398722530907, 243.92354583740234, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 517.49398722530907, 0., 336.11313629150391,
       -1721.2989232359848, 0., 517.49398722530907, 243.92354583740234,
       0., 0., 0., 1., 0. ]
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ 1., 0., 0., -336.11313629150391, 0., 1., 0.,
       -243.92354583740234, 0., 0., 0., 517.49398722530907, 0., 0.,
       0.30064155635003681, 0. ]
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
rms_per_point_px: 0.21449068193298598
rms_per_coordinate_px: 0.15166781569614127
rms_definition: "per point: sqrt(mean |q - q_hat|^2) over inlier dots of both cameras (OpenCV\'s); per coordinate: that / sqrt(2) (mrcal\'s)"
rms_per_point_px_1: 0.20966789389980084
rms_per_point_px_2: 0.21920073308367791
epipolar_rms_px: 0.17614147642498396
epipolar_definition: "RMS over inlier dots seen by both cameras of the distance to the epipolar line of the match, in both images, distortion removed"
noise_sigma_px: 0.15399363530412921
sigma_baseline_squares: 0.0014946669090107885
sigma_T_squares: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0014948135125139857, 0.0013214649324083669,
       0.00083808698488979552 ]
sigma_rotation_deg: 0.0096117106798786038
sigma_rotation_axes_deg: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.0059165377096648116, 0.0066242242623386852,
       0.0036741280116580326 ]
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
n_dots_rejected: 3
length_unit: squares
baseline: 3.3262201411560706
fix_intrinsics: 1
board: "9x6"
square: 1.
square_unit: square
parameters: "{\"detector\": \"auto\", \"model\": \"opencv5\", \"rectify\": {\"alpha\": 0.0, \"zero_disparity\": true}, \"rig\": {\"fix_intrinsics_left\": true, \"fix_intrinsics_right\": true, \"lens_model\": null, \"max_iterations\": 100, \"max_rounds\": 6, \"min_inlier_fraction\": 0.5, \"min_outlier_px\": 0.15, \"min_pair_rms_px\": 0.01, \"min_points\": 6, \"noise_px\": null, \"reject_k\": 4.0, \"reject_pair_ratio\": 3.0}}"
inputs: "{\"board\": \"9x6\", \"command\": \"\", \"left\": [\"/work/shared/data/opencv-stereo-chessboard/left01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/left14.jpg\"], \"right\": [\"/work/shared/data/opencv-stereo-chessboard/right01.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right02.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right03.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right04.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right05.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right06.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right07.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right08.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right09.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right11.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right12.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right13.jpg\", \"/work/shared/data/opencv-stereo-chessboard/right14.jpg\"], \"square\": 1.0, \"square_unit\": \"square\"}"
runecal_version: "0.1.0"
