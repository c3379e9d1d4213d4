"""The in-process simulation (`slungload sim`): scenarios, the simulate loop and its compiled twin, history, stops."""
