"""Visual servoing: the closed-loop alignment on a block's fiducials, and the ViSP-shaped
parts it is built from.

The alignment (:mod:`~picker.visual_servo.align`, :class:`~picker.visual_servo.align.Aligner`
built from a rig) servos the arm in joint space until the block's four fiducials sit at s*
(:mod:`~picker.visual_servo.desired` plans s*, :mod:`~picker.visual_servo.teach` records a
taught one); its parameters and results are in :mod:`~picker.visual_servo.align_result`,
the fine phase's tick-grid steps in :mod:`~picker.visual_servo.ticks`.

In the shape of ViSP's vpServo: point features (:mod:`~picker.visual_servo.features`),
their interaction matrices (:mod:`~picker.visual_servo.interaction`), depth sources
(:mod:`~picker.visual_servo.depth`), gains (:mod:`~picker.visual_servo.gains`), control
laws (IBVS in camera and joint space, :mod:`~picker.visual_servo.laws`; PBVS,
:mod:`~picker.visual_servo.pose_task`), and a free-flying camera simulator driven by
scenario files (:mod:`~picker.visual_servo.scenario`, :mod:`~picker.visual_servo.simulator`)
whose targets may move (:mod:`~picker.visual_servo.target_motion`).

The laws as objects (:mod:`~picker.visual_servo.servo_law`: ``reset(s*)``, then
``command(features, q, measured velocity)`` on a camera or joint actuation), by name in
:mod:`~picker.visual_servo.law_registry`: IBVS and PBVS
(:mod:`~picker.visual_servo.law_proportional`), the integral law
(:mod:`~picker.visual_servo.law_pi`), estimate-predict-compensate with a Kalman filter
(:mod:`~picker.visual_servo.law_kalman`) and the Broyden law
(:mod:`~picker.visual_servo.law_broyden`).
"""
