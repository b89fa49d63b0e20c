"""What the host attaches to the chip and the board: serial bridges (pty, TCP, memory)
and the VCD tracer. Imports ``protocol``, ``emulator.chip`` and ``emulator.devices``."""
