"""wheelchaird: the intelligent wheelchair controller daemon (fuzzy goal seeking, fuzzy obstacle avoidance, EKF)."""
