"""Fabrication: cutting templates, unit order map, bill of materials, finger STL and the printable build guide.

Everything here is generated from one pad design file (``vitac_hw.pad.design``), so a 16x16, 8x8 or
12x32 pad gets templates, order maps and instructions that agree with the geometry pose and policy use.
"""
