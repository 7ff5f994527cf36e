(EmbroForm engrave calibration rectangle + centre cross on the stabiliser)
(GRBL 1.1, laser mode $32=1 assumed, $30=1000)
(X0 Y0 = hoop centre = embroidery origin, mm)
(engrave 2% = S20, 6000 mm/min)
(print-driver lasers: 2% power, 100% speed, 500 Hz)
G21 G90 G94
M5 S0
(pass 1 of 1)
M5 S0
G0 X-41.569 Y-48
M4 S20
G1 X41.569 Y-48 F6000
G1 X41.569 Y48
G1 X-41.569 Y48
G1 X-41.569 Y-48
M5 S0
G0 X-41.569 Y0
M4 S20
G1 X41.569 Y0 F6000
M5 S0
G0 X0 Y-48
M4 S20
G1 X0 Y48 F6000
M5 S0
G0 X0 Y0
M5
M2
