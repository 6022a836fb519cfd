"""The database layer: models, engines, migrations and every query."""

# Bounds and vocabularies of stored values, here and not in models so that the CLI checks its
# flags against them without importing SQLAlchemy.

# Primary keys are INTEGER columns: 32-bit on PostgreSQL, which refuses a larger id even in a
# WHERE clause (SQLite's are 64-bit). Ids from outside are checked against this bound first.
MAX_ROW_ID = 2**31 - 1
MAX_SEED = 2**63 - 1  # the seed columns (sessions, simulation runs) are signed 64-bit integers
MAX_STUDY_NAME = 200  # characters of studies.name
# How a participant's answer that differs from the simulated human's is handled (the
# answer_check columns): asked again (the published interface) or accepted as given.
ANSWER_CHECK_MODES: tuple[str, ...] = ("retry", "accept")
MAX_PLATFORM_ID = 200  # characters of a stored recruitment id (participant_sessions.platform_id)
