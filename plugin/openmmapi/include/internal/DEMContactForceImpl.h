#ifndef VIBRO_OPENMM_DEM_CONTACT_FORCE_IMPL_H_
#define VIBRO_OPENMM_DEM_CONTACT_FORCE_IMPL_H_

#include "DEMContactForce.h"
#include "openmm/Kernel.h"
#include "openmm/internal/ForceImpl.h"
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace VibroOpenMM {

/**
 * The internal implementation of DEMContactForce: owns the platform kernel of a context.
 */
class OPENMM_EXPORT_VIBRO DEMContactForceImpl : public OpenMM::ForceImpl {
public:
    explicit DEMContactForceImpl(const DEMContactForce& owner);
    void initialize(OpenMM::ContextImpl& context);
    const DEMContactForce& getOwner() const {
        return owner;
    }
    void updateContextState(OpenMM::ContextImpl& context, bool& forcesInvalid) {
    }
    double calcForcesAndEnergy(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy, int groups);
    /** vibro_sample_time = -1 and vibro_body<k>_angle = 0 for each rotating body k. */
    std::map<std::string, double> getDefaultParameters();
    std::vector<std::string> getKernelNames();
    void updateParametersInContext(OpenMM::ContextImpl& context);
    void drainEvents(OpenMM::ContextImpl& context, std::vector<double>& events);
    void getContactState(OpenMM::ContextImpl& context, std::vector<double>& state);
    void setContactState(OpenMM::ContextImpl& context, const std::vector<double>& state);
    void getStepMaxOverlapFractions(OpenMM::ContextImpl& context, std::vector<double>& fractions);
    /**
     * The particle parameters of a force as plain arrays in System order, for the kernels of every
     * platform (each resized to the force's particle count): radius (mm), type, role, body, segment,
     * body-frame normal (nx, ny), arcs (9 per particle, see DEMContactForce::setBoundaryArc: curvature,
     * start line t, h, c, s, end line t, h, c, s; zeros for media; every boundary particle must have
     * its arc), and rotationSlot: for a boundary particle of a rotating body the index of its body in
     * getRotatingBodies() (sorted), else -1.
     */
    static void getParticleArrays(const DEMContactForce& force, std::vector<double>& radius, std::vector<int>& type,
                                  std::vector<int>& role, std::vector<int>& body, std::vector<int>& segment,
                                  std::vector<double>& normalX, std::vector<double>& normalY,
                                  std::vector<double>& arcs, std::vector<int>& rotationSlot);
private:
    const DEMContactForce& owner;
    OpenMM::Kernel kernel;
    // What a Context fixes when it is created (updateParametersInContext refuses to change it)
    int numParticles = 0;
    bool includeElastic = true;
    std::vector<int> rotatingBodies;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_DEM_CONTACT_FORCE_IMPL_H_
