"""Design comparison: how candidate electrode-gap designs behave under a posterior."""
