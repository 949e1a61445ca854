"""The REST + WebSocket API (FastAPI): :func:`gcs.api.app.create_app`.

:mod:`.app` assembles the app from one router a resource (:mod:`.routes_fields`,
:mod:`.routes_plans`, :mod:`.routes_missions`, :mod:`.routes_coverage`,
:mod:`.routes_vehicles`, :mod:`.routes_live`, :mod:`.routes_system`); they share
:mod:`.deps`, :mod:`.views`, :mod:`.errors`, :mod:`.auth` and :mod:`.schemas`.
"""
