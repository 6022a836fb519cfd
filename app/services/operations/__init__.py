"""What a lab server tells its operator: the app's events as log lines and its Prometheus
metrics (``telemetry``).

It may import ``app.db``; it knows no HTTP. The web and the CLI use only the names exported
here.
"""
