"""Running a study: protocol and plan, the virtual and terminal participant, the study folder, journal and runner, tuning a person's gains."""
