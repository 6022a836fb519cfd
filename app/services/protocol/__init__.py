"""The protocol a participant walks through: consent, instructions, practice, training,
questionnaire and debrief (docs/study-protocol.md).

One module per job:

- ``spec``: a study's protocol configuration (which pages are on, the texts, the questionnaire
  items), parsed and validated from its JSON form;
- ``markdown``: the experimenter's texts rendered as safe HTML (no raw HTML passes);
- ``practice``: the scripted practice questions on the session's map, and their checking;
- ``questionnaire``: a submitted questionnaire checked against its items;
- ``steps``: the participant's walk through the pages (consent, page visits, practice attempts,
  the questionnaire), stored in the database;
- ``summary``: what the analysis page and the export show of it.
"""
