"""What a lab server tells its operator: the app's events as log lines and its Prometheus
metrics (``telemetry``).

It may import ``app.db``; it knows no HTTP. The other services call it; the web reads what it
recorded through prometheus_client (app.web.metrics), so it exports nothing.
"""
