"""The optimal control problem: costs and constraints (objective, constraints, references, path_following)
and their transcription into an NLP (transcription, layout)."""
