"""Stateful (hypothesis RuleBasedStateMachine) tests: random sequences of events never make the chair move unasked."""
