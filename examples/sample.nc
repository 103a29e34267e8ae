%
(pkm_control sample: a 250 x 250 mm contour with rounded corners, in mm)
(inside the work area of all three preset machines; used by the tests)
N10 G21 G90
N20 G0 X250 Y200              (the first motion: the path starts here)
N30 G1 X400 Y200 F1200        (1200 mm/min = 0.02 m/s)
N40 G3 X450 Y250 I0 J50       (quarter arc, I/J form)
N50 G1 Y350
N60 G3 X400 Y400 R50          (quarter arc, R form)
N70 G1 X250
N80 G91 G3 X-50 Y-50 I0 J-50  (incremental)
N90 G1 Y-100
N100 G3 X50 Y-50 R50
N110 G90
%
