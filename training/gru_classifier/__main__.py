"""``python -m training.gru_classifier``: see ``training.gru_classifier.classifier``."""

import sys

from training.gru_classifier.classifier import main

sys.exit(main())
