"""Exporters of a segment job's results to BIM exchange formats: IFC4 (model.ifc) and BCF 3.0 (review.bcf)."""
