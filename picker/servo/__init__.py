"""Visual servoing, in the shape of ViSP's vpServo: point features and their interaction
matrices, depth sources, gains, control laws (IBVS in camera and joint space, PBVS), and a
free-flying camera simulator driven by scenario files.

Modules: :mod:`~picker.servo.features`, :mod:`~picker.servo.interaction`,
:mod:`~picker.servo.depth`, :mod:`~picker.servo.gains`, :mod:`~picker.servo.laws`,
:mod:`~picker.servo.scenario`, :mod:`~picker.servo.simulator`.
"""
