//! Scene renderer: the table and the tea bag seen from the wrist camera.
