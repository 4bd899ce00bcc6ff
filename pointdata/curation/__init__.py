"""S and H curation: images, masks, pointing labels, crops, edge-case tags, statistics."""
