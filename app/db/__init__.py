"""The database layer: models, engines, migrations and every query."""

# Primary keys are INTEGER columns: 32-bit on PostgreSQL, which refuses a larger id even in a
# WHERE clause (SQLite's are 64-bit). Ids from outside are checked against this bound first.
# (Here, not in models: the CLI checks ids without importing SQLAlchemy.)
MAX_ROW_ID = 2**31 - 1
