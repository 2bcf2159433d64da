"""MAVLink side of the service: connection strings, message builders, telemetry, the link."""
