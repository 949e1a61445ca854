"""Coverage path planning for a leader–follower formation of spraying drones (pure: no I/O).

:func:`gcs.planning.planner.plan_field` runs the stages in order: the field spec
(:mod:`.field_spec`) → lanes (:mod:`.lanes`) → the band's route and speed profile
(:mod:`.route`) → the formation's flight through the improved APF (:mod:`.windows`,
:mod:`.flight`, :mod:`.apf`) → the pump (:mod:`.pump`) → re-fly legs (:mod:`.refly_flight`)
→ checks, metrics and predicted coverage (:mod:`.plan_metrics`) → the plan document
(:mod:`.document`, :mod:`.plan`).
"""
