"""The ATmega1284p: a core that knows no peripheral (time, interrupts, the main program,
the register file) and one module per peripheral, assembled by ``mcu.py``.

Imports nothing of ours outside ``emulator.chip`` (``tests/test_import_rules.py``)."""
