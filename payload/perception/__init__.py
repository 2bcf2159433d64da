"""Landing-site perception: camera frame -> model input, model output -> safe/unsafe decisions.

Everything here is pure functions except three small state holders (`e2.TemporalHistory`,
`verdict.SiteVote`, `pipeline.Perception`). `pipeline.Perception` is the one entry point that
`payload replay`, `payload validate` and the live service share.
"""
