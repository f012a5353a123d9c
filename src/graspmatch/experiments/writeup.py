from graspmatch.experiments.report import Document
def build_report(R):
    return Document("stub")
