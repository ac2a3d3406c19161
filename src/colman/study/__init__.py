"""``colman study``: a named set of training runs, their evaluations and a report (docs/study.md).

- :mod:`colman.study.spec`: the study folder's ``study.toml``;
- :mod:`colman.study.runner`: what is done, and the ``colman`` commands that do the rest;
- :mod:`colman.study.report`: Tables I-III, Figures 5-7 and the significance statement;
- :mod:`colman.study.stats`: paired tests (pure functions); :mod:`colman.study.paper`: the paper's values.
"""
