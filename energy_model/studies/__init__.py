"""Reproduction and validation studies built on the library modules of :mod:`energy_model`.

Modules
-------
* :mod:`energy_model.studies.simulation`: simulated trials of the thesis's experiments
  (chapter 4) with the published figures (Tables 5.1 and 5.3);
* :mod:`energy_model.studies.reproduce`: the chapter-5 results reproduced on those trials
  (``evplan reproduce``);
* :mod:`energy_model.studies.validation`: k-fold cross-validation of the trip energy on the
  MOTIVES road trips (``evplan validate motives``);
* :mod:`energy_model.studies.model_study`: model variants fitted and scored on the same
  folds (``evplan validate motives --model-study``);
* :mod:`energy_model.studies.gsdc`: speed error of phone fixes against the SPAN reference
  (``evplan validate gsdc``).
"""
