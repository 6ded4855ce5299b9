"""The stream's before/after pictures: for a take of points (``points``) and of blendshape weights (``weights``)."""
