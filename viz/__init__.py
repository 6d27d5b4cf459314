"""Views of motions: filmstrip previews (``viz.preview``), per-DOF curve plots, the paper's
Fig. 4 (``viz.curves``), and the HTML report, a folder that opens offline, with an in-page 3D
player (``viz.report``, ``viz.runs``).

Import from the modules: the report's encoder runs in every enrich worker, which should not
pay for importing matplotlib (the previews' and plots') to use it.
"""
