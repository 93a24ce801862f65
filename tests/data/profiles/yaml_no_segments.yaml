description: a list with nothing in it
segments: []
