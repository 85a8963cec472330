"""The reading board: KiCad wrapper, pin map, netlist, BOM, fab export and Gerber checks."""
