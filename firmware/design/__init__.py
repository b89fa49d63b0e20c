"""Host-side design tool of the control law (a code generator, not firmware).

Information: ``python3 -m firmware.design`` reads the physical parameters
(``plant.params``) and the board (``firmware.board``), designs the per-axis
LQR state feedback and steady-state Kalman observers with scipy on the linear
model of thesis 2.25-2.36 at the 128 Hz frame, compares the gains with
tables 6.1 and 6.2, quantises every constant to its fixed-point format and
writes ``firmware/law_constants.py`` (and, on request, the C header of the
flashable twin). ``firmware.design.reference`` is the float twin of the
integer law; ``firmware.design.error_budget`` bounds the integer law's
quantisation error against it. This package may use
floats, numpy and scipy; the firmware proper imports only the generated
integers.
"""
