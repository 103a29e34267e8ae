%
(pkm_control demo part, in mm, workpiece frame)
(fits the work area of all three presets: 1 x 1 m for the orthoglide and)
(biglide1, 1.59 x 0.63 m for biglide2; every move stays 40 mm inside it)
(outer contour with rounded corners, a circular boss, a rectangular pocket)
N10 G21 G90
N20 G0 X100 Y40 F15000          (start of the contour, bottom edge)
N30 G1 X890 Y40                 (bottom edge)
N40 G3 X940 Y90 I0 J50          (rounded corner, I/J form)
N50 G1 Y540                     (right edge)
N60 G3 X890 Y590 R50            (rounded corner, R form)
N70 G1 X100                     (top edge)
N80 G3 X50 Y540 I0 J-50
N90 G1 Y90                      (left edge)
N100 G3 X100 Y40 R50            (back to the start)
N110 G0 X260 Y315               (to the boss)
N120 G2 X260 Y315 I-80 J0       (full circle, clockwise, r = 80 mm)
N130 G0 X420 Y235               (to the pocket corner)
N140 G1 X780                    (pocket: zigzag, 40 mm step)
N150 G91 G1 Y40
N160 G1 X-360
N170 G1 Y40
N180 G1 X360
N190 G1 Y40
N200 G1 X-360
N210 G1 Y40
N220 G1 X360
N230 G90 G1 X420                (last pass back along the top, y = 395 mm)
N240 G1 Y235                    (close the pocket outline)
%
