"""Gain design: static output feedback (Appendix, Eqs. A7-A12), the phase-gain and decentralised
designs (Sec. 4.5), robustness, gain and delay margins, stability maps, the LQR (Sec. 4.6), placement,
passive tuning, response limits, the design cache and design progress.
"""
