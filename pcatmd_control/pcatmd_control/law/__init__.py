"""What runs each sample: the phase-control law (Eq. 12), the reference-velocity predictor
(Eqs. 16-18), the held command's delay and the interlocks.
"""
