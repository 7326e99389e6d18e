"""What the API and the worker share: settings, database, upload store and queue configuration (no torch, no HTTP)."""
