"""The hostile-input campaign: cases sent over real topics to a node set on simulated axes.

:mod:`~pkm_control.tools.campaign.cases` lists the cases by group,
:mod:`~pkm_control.tools.campaign.runner` sends them and judges each from
outside (a refusal with a code and a reason, every node alive and answering,
no motion at the axes), :mod:`~pkm_control.tools.campaign.fuzz` generates
messages of every input type with hypothesis, and
:mod:`~pkm_control.tools.campaign.cli` is ``pkm-campaign``.
"""
