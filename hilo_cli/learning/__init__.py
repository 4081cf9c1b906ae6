"""Learned components: feed-forward networks (PyTorch) and Gaussian processes (scikit-learn), trained from a
spec's data and rebuilt as CasADi expressions from their weights and hyperparameters, so that the controller
never calls back into torch or scikit-learn. torch and scikit-learn are imported only to train."""
