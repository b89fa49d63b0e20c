"""The vision computer's model, shared by ``fcgs vision`` and ``fcemu fly`` (docs/vision.md).

The camera port's wire format (:mod:`vision.camera`), the PTAM behavioural error model
(:mod:`vision.ptam`, parameters in :mod:`vision.params`), the EKF (:mod:`vision.ekf`),
the similarity alignment (:mod:`vision.align`) and the byte-in / byte-out vision
computer (:mod:`vision.computer`). It imports only ``protocol`` (and numpy), so both the
ground station and the emulator's testbed may use it (docs/architecture.md).
"""
