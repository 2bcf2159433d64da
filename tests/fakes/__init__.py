"""The one set of test fakes, imported as `tests.fakes.<module>`.

- `backends`: `BrightIsSafe`, a model whose P(safe) is the input brightness (deterministic decisions).
- `video`: synthetic scenes and the video writer.
- `service`: the service tests' picklable backend recipe, a switchable camera, a free UDP port.
- `autopilot`: `SimAutopilot`, a simulated flight controller on 127.0.0.1.
"""
