"""HTTP API and web page (FastAPI): maps, behavioural-map builds, destinations, live status.

``services.api.app.create_app`` builds the app; ``services.api.service.ApiService`` runs it
(uvicorn in a background thread) as the ``api`` process on the bus.
"""
