"""The rooms stage: the 30 living rooms as data, made by a seeded procedural layout and furnishing."""
