"""BDEdepth: networks, augmentations, losses, training and evaluation of self-supervised depth."""
