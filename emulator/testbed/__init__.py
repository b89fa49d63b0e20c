"""The composition layer: the rig (firmware + board + plant), the flight harness, the
``fcemu`` commands and the AVR runner. The only part of ``emulator`` that knows the
firmware and the plant."""
