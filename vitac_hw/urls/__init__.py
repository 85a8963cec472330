"""pyserial URL handlers: ``sim://`` (simulated board and gauge) and ``replay://`` (recordings).

pyserial imports ``<package>.protocol_<scheme>`` for every package listed in
``serial.protocol_handler_packages``; ``vitac_hw`` adds this one on import.
"""
