"""Visual servoing, in the shape of ViSP's vpServo: point features and their interaction
matrices, depth sources, gains, control laws (IBVS in camera and joint space, PBVS), and a
free-flying camera simulator driven by scenario files.

Modules: :mod:`~picker.visual_servo.features`, :mod:`~picker.visual_servo.interaction`,
:mod:`~picker.visual_servo.depth`, :mod:`~picker.visual_servo.gains`,
:mod:`~picker.visual_servo.laws`, :mod:`~picker.visual_servo.scenario`,
:mod:`~picker.visual_servo.simulator`.
"""
