"""The accelerometer's band-pass filter: the IIR filter (Eqs. 6-7) and its design from the
building's modes (Sec. 4.4).
"""
