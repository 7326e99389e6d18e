"""Database layer shared by the API and the worker: models, engine/session, schema-version check."""
