"""``colman study``: a named set of training runs, their evaluations and a report (docs/study.md).

- :mod:`colman.study.spec`: the study folder's ``study.toml``;
- :mod:`colman.study.state`: what is done (read from the study's folder) and how long the rest takes;
- :mod:`colman.study.runner`: the ``colman`` commands that do the rest;
- :mod:`colman.study.report`: Tables I-III, Figures 5-7 and the significance statement;
- :mod:`colman.study.stats`: paired tests (pure functions); :mod:`colman.study.paper`: the paper's values.
"""
