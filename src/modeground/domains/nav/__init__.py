"""2D polygon navigation: a point robot moves through a chain of convex polygons."""
