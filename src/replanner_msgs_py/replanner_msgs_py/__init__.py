"""REPlanner messages: the market's typed dataclasses, their strict JSON codec, the schema."""
