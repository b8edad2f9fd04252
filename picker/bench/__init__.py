"""Every ``picker bench``: the only package that adds benchmark noise or times code.

Each bench prints one JSON object and, beside its own figures, measures a baseline on the
same input in the same run and reports the ratio, so that figures travel between machines
that differ 2-4x in speed.
"""
