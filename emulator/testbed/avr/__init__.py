"""Run the C twin under ``firmware/avr/`` on simavr's ATmega1284p core.

* :mod:`emulator.testbed.avr.toolchain` finds avr-gcc, the host C compiler and
  libsimavr, and says plainly what is missing.
* :mod:`emulator.testbed.avr.build` compiles the host runner (a small C program
  against libsimavr) and the AVR harness ELF, caching both under
  ``firmware/avr/build/``.
* :mod:`emulator.testbed.avr.runner` starts the runner on an ELF and speaks the
  harness's request/reply protocol over the AVR's USART0.
* :mod:`emulator.testbed.avr.layout` gives each law record field's C range (from
  the ``FIELDS`` tuples) for vector generation.
* :mod:`emulator.testbed.avr.equiv` compares the Python law with the AVR build.
* :mod:`emulator.testbed.avr.costs` measures the cycle-cost table
  ``firmware/cycle_costs_measured.py``.

See ``docs/flash_equivalence.md``.

This package never imports ``firmware`` (see docs/CONTRIBUTING.md): callers
hand it the law module.
"""
