"""Configuration: specimen files, the ATMD/filter/robustness sections, bundled and generated
buildings, the files a user names (input, output directory) and the unknown-key hints.
"""
