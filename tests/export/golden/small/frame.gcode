(EmbroForm frame: bounding box of the cut at zero power [laser off])
(GRBL 1.1, laser mode $32=1 assumed, $30=1000)
(X0 Y0 = hoop centre = embroidery origin, mm)
G21 G90 G94
M5 S0
G0 X-30 Y-30
G1 X30 Y-30 S0 F3000
G1 X30 Y30 S0
G1 X-30 Y30 S0
G1 X-30 Y-30 S0
M5 S0
G0 X0 Y0
M5
M2
